"""The lab's subcommands of ``slopemap`` (entry point group ``slopemap.commands``): ``demo`` and
``bench``. Each module has the service's ``configure(parser)``/``run(args)`` pair and a ``HELP``."""
