"""The ``jitterloop`` command line: one registry of commands, one module a command.

:data:`COMMANDS` maps every command to the module that adds it. Each module
has ``register(subparsers)``, which adds its parsers with
``set_defaults(func=...)``; a ``func`` raises :class:`CliError` (or a
``ValueError``/``OSError``) for user errors, printed as one line with exit
status 2. Only the module of the command being run is imported, so a
service process starts in a fraction of a second; ``--help`` imports them
all, and they import their heavy dependencies inside the command function.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from jitterloop.services.cli.common import CliError

__all__ = ["COMMANDS", "main", "build_parser", "CliError"]

_PKG = "jitterloop.services.cli."

#: Command -> module (under ``jitterloop.services.cli``) that registers it,
#: in the order ``--help`` lists them.
COMMANDS: dict[str, str] = {
    "reproduce": "reproduce",
    "run": "run",
    "keygen": "keygen",
    "service": "service",
    "bench": "bench",
    "diagnose": "diagnose",
    "make-cases": "diagnose",
    "sweep": "sweep",
    "report": "report",
    "view": "record",
    "analyze": "record",
    "sensitivity": "sensitivity",
    "chaos": "chaos",
    "scenario": "scenario",
    "cost": "cost",
    "compose": "compose",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``jitterloop`` parser; with a known ``command``, only what that command needs."""
    from jitterloop import __version__

    parser = argparse.ArgumentParser(
        prog="jitterloop",
        description=(
            "Networked control under timing uncertainty: the adaptive pole-placement loop of "
            "'Improving the control performance of a real-time distributed control system under "
            "variable sampling to actuation delay', run, recorded and analysed."
        ),
    )
    parser.add_argument("--version", action="version", version=f"jitterloop {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = [COMMANDS[command]] if command in COMMANDS else list(dict.fromkeys(COMMANDS.values()))
    for module_name in modules:
        importlib.import_module(_PKG + module_name).register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``jitterloop`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command).parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ValueError, OSError) as exc:
        print(f"jitterloop {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jitterloop {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
