"""The Foxglove port: a TCP relay in front of foxglove-sdk's server that accepts both subprotocol names.

The Foxglove WebSocket protocol's clients (``@foxglove/ws-protocol``, Lichtblick, Foxglove's own
app) offer ``foxglove.websocket.v1``; foxglove-sdk 0.30.3's server accepts only
``foxglove.sdk.v1`` (the same messages) and refuses any other offer with HTTP 400. The SDK's server
cannot be told otherwise, so it listens on a loopback port of its own and this relay holds the
view's Foxglove port: it renames the offer in the client's handshake request, renames the
server's answer back to the name the client offered, then passes every byte through unchanged.

Functional core: :func:`rewrite_request` and :func:`rewrite_response` on the handshake heads;
imperative shell: :class:`SubprotocolRelay`, an asyncio server in a thread of its own.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading

log = logging.getLogger("slopemap.view")

#: The name the Foxglove WebSocket protocol's specification and its clients offer.
SPEC_PROTOCOL = "foxglove.websocket.v1"
#: The name foxglove-sdk's server accepts.
SDK_PROTOCOL = "foxglove.sdk.v1"
_HEADER = b"sec-websocket-protocol"
#: A handshake head larger than this is refused (a browser's is under 2 kB), bytes.
MAX_HEAD_BYTES = 16 * 1024


def _split(head: bytes) -> list[bytes]:
    return head.split(b"\r\n")


def _protocol_line(line: bytes) -> list[str] | None:
    """The subprotocol names of a ``Sec-WebSocket-Protocol`` header line, or None for another line."""
    name, sep, value = line.partition(b":")
    if not sep or name.strip().lower() != _HEADER:
        return None
    return [p.strip() for p in value.decode("latin-1").split(",") if p.strip()]


def rewrite_request(head: bytes) -> tuple[bytes, str | None]:
    """A client's handshake request head (up to and without the blank line) with an offer of
    :data:`SPEC_PROTOCOL` (and not :data:`SDK_PROTOCOL`) made an offer of :data:`SDK_PROTOCOL`;
    and the name to give the client back in the answer (None: the answer passes unchanged)."""
    lines = _split(head)
    for i, line in enumerate(lines):
        offered = _protocol_line(line)
        if offered is None:
            continue
        if SDK_PROTOCOL in offered or SPEC_PROTOCOL not in offered:
            return head, None
        lines[i] = b"Sec-WebSocket-Protocol: " + SDK_PROTOCOL.encode()
        return b"\r\n".join(lines), SPEC_PROTOCOL
    return head, None


def rewrite_response(head: bytes, client_protocol: str | None) -> bytes:
    """The server's handshake answer head with its chosen :data:`SDK_PROTOCOL` named
    ``client_protocol``, the name the client offered (None: unchanged)."""
    if client_protocol is None:
        return head
    lines = _split(head)
    for i, line in enumerate(lines):
        chosen = _protocol_line(line)
        if chosen == [SDK_PROTOCOL]:
            lines[i] = b"Sec-WebSocket-Protocol: " + client_protocol.encode()
    return b"\r\n".join(lines)


async def _read_head(reader: asyncio.StreamReader) -> bytes | None:
    """An HTTP head up to and without its blank line; None when the peer closed or sent too much."""
    try:
        data = await reader.readuntil(b"\r\n\r\n")
    except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError):
        return None
    return data[:-4]


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(1 << 16):
            writer.write(data)
            await writer.drain()
    except ConnectionError:
        pass
    finally:
        writer.close()


class SubprotocolRelay:
    """Listens on ``host:port`` (0: a free port; :attr:`port` says which) and relays each connection
    to the SDK's server on ``127.0.0.1:upstream_port``, renaming the subprotocol in the handshake.

    Binds in the constructor, so a port in use raises :class:`OSError` before anything starts.
    """

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self.upstream_port = upstream_port
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
            self._sock.listen(64)
        except OSError:
            self._sock.close()
            raise
        self.port = self._sock.getsockname()[1]
        self._loop = asyncio.new_event_loop()
        self._server: asyncio.base_events.Server | None = None
        self._thread = threading.Thread(target=self._run, name="view-foxglove-relay", daemon=True)
        self._ready = threading.Event()

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(5)

    def close(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5)
        self._sock.close()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._relay, sock=self._sock, limit=MAX_HEAD_BYTES))
        self._ready.set()
        try:
            self._loop.run_forever()
        finally:
            self._server.close()
            self._loop.close()

    async def _relay(self, client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        try:
            head = await _read_head(client_r)
            if head is None:
                return
            head, answer_as = rewrite_request(head)
            try:
                server_r, server_w = await asyncio.open_connection("127.0.0.1", self.upstream_port,
                                                                   limit=MAX_HEAD_BYTES)
            except OSError as exc:
                log.warning("foxglove: the server behind the Foxglove port is not reachable: %s", exc)
                return
            server_w.write(head + b"\r\n\r\n")
            answer = await _read_head(server_r)
            if answer is None:
                server_w.close()
                return
            client_w.write(rewrite_response(answer, answer_as) + b"\r\n\r\n")
            await asyncio.gather(_pipe(client_r, server_w), _pipe(server_r, client_w))
        finally:
            client_w.close()
