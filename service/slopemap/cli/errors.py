"""How a command says it failed: one line on stderr, ``PROG: reason``, and an exit code."""

from __future__ import annotations

import sys

#: Exit codes shared by the commands: a failure at run time (Zenoh, a file, a check), and bad
#: arguments or configuration.
EXIT_FAILURE, EXIT_USAGE = 1, 2
#: After SIGINT, as a shell reports it.
EXIT_INTERRUPTED = 130


class ToolExit(Exception):
    """End the command with ``code``; what went wrong has been printed already. ``main`` returns
    the code, so a helper deep in a command can stop it without every caller checking."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def fail(prog: str, text: str, code: int = EXIT_USAGE) -> int:
    """Print ``prog: text`` to stderr and return ``code`` (default 2: bad arguments or configuration)."""
    print(f"{prog}: {text}", file=sys.stderr)
    return code
