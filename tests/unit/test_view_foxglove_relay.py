"""The Foxglove port's handshake renaming: the protocol's subprotocol name offered, the SDK's asked."""

from slopemap.view.foxglove_proxy import SDK_PROTOCOL, SPEC_PROTOCOL, rewrite_request, rewrite_response

REQUEST = (b"GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
           b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n")
ANSWER = (b"HTTP/1.1 101 Switching Protocols\r\nupgrade: websocket\r\nconnection: Upgrade\r\n"
          b"sec-websocket-accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\nsec-websocket-protocol: foxglove.sdk.v1")


def test_an_offer_of_the_protocols_name_is_asked_of_the_sdk_by_its_name_and_answered_back():
    head, answer_as = rewrite_request(REQUEST + b"sec-websocket-protocol: foxglove.websocket.v1")
    assert head.endswith(b"\r\nSec-WebSocket-Protocol: foxglove.sdk.v1") and answer_as == SPEC_PROTOCOL
    assert rewrite_response(ANSWER, answer_as).endswith(b"\r\nSec-WebSocket-Protocol: foxglove.websocket.v1")


def test_an_offer_naming_the_sdks_protocol_passes_unchanged():
    offered = REQUEST + f"Sec-WebSocket-Protocol: {SPEC_PROTOCOL}, {SDK_PROTOCOL}".encode()
    assert rewrite_request(offered) == (offered, None)
    assert rewrite_response(ANSWER, None) == ANSWER


def test_a_request_without_an_offer_passes_unchanged():
    assert rewrite_request(REQUEST) == (REQUEST, None)
