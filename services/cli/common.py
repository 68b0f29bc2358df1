"""What every command shares: the user-error type and the output-folder rules."""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["CliError", "default_out", "fresh_dir"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def default_out(kind: str) -> Path:
    """``runs/KIND-TIMESTAMP``: where a command writes when no ``--out`` is given."""
    return Path("runs") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def fresh_dir(path: Path) -> Path:
    """``path`` if it is new or empty; a :class:`CliError` otherwise (nothing is overwritten)."""
    if path.exists() and any(path.iterdir()):
        raise CliError(f"output folder {path} exists and is not empty: choose another --out (nothing was overwritten)")
    return path
