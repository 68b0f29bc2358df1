"""The command line: one registry of commands (:mod:`.main`), shared helpers (:mod:`.common`), one module a command."""

from jitterloop.services.cli.common import CliError
from jitterloop.services.cli.main import COMMANDS, build_parser, main

__all__ = ["COMMANDS", "CliError", "build_parser", "main"]
