"""`slopemap` command line: one subcommand per module of this package.

Each subcommand module exposes ``configure(parser)`` and ``run(args) -> int``; what they share
lives beside them: :mod:`~slopemap.cli.flags` (the configuration flags), :mod:`~slopemap.cli.errors`
(one-line failures and exit codes), :mod:`~slopemap.cli.session` (a tool's Zenoh session),
:mod:`~slopemap.cli.signals`, :mod:`~slopemap.cli.progress` and :mod:`~slopemap.cli.logs`.
Library code never imports this package.

Other distributions add subcommands through the ``slopemap.commands`` entry point group: each
entry names a module with the same ``configure``/``run`` pair and a ``HELP`` line. The lab
(``slopemap-lab``: ``demo``, ``bench``) is one; the service itself never names it.
"""

from __future__ import annotations

import argparse
import importlib
from importlib.metadata import entry_points
from types import ModuleType

from slopemap import __version__

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("slopemap.cli.serve", "run the Zenoh service"),
    "config": ("slopemap.cli.config", "print the effective configuration and where each value came from"),
    "snapshot": ("slopemap.cli.snapshot", "fetch the latest map from a running service and render it"),
    "health": ("slopemap.cli.health", "exit 0 when a running service is seen alive"),
    "replay": ("slopemap.cli.replay", "replay a rosbag2 drive into the map"),
    "record": ("slopemap.cli.record", "record the live input keys to a rosbag2 file"),
    "schemas": ("slopemap.cli.schemas", "write or check the JSON Schemas of the messages"),
    "view": ("slopemap.cli.view", "watch a running service live in a browser (and Foxglove)"),
}


#: the entry point group through which other distributions add subcommands
COMMAND_GROUP = "slopemap.commands"


def _commands() -> list[tuple[str, ModuleType, str]]:
    """``(name, module, help)`` of every subcommand: the service's own, then the installed plugins'."""
    found = [(name, importlib.import_module(module_name), help_text)
             for name, (module_name, help_text) in COMMANDS.items()]
    for ep in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        if ep.name in COMMANDS:
            continue  # a plugin never shadows a command of the service
        module = ep.load()
        found.append((ep.name, module, getattr(module, "HELP", "")))
    return found


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slopemap", description="Ground-slope mapping service on Zenoh.")
    parser.add_argument("--version", action="version", version=f"slopemap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module, help_text in _commands():
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        module.configure(cmd)
        cmd.set_defaults(_run=module.run, _parser=cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    from slopemap.cli.errors import ToolExit

    args, extra = build_parser().parse_known_args(argv)
    if extra:  # said by the subcommand, with its own usage, not the top level's
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args._run(args) or 0)
    except ToolExit as exc:
        return exc.code
    except KeyboardInterrupt:
        return 130
