"""The bag package's one error type, and how a library's exception becomes its one-line reason."""


class BagError(Exception):
    """A bag that cannot be used, with a one-line reason; the commands print it and exit 2."""


def why(exc: BaseException) -> str:
    """``Type: first line of the message``, the reason a BagError gives for a library's failure."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
