"""What every command shares: the user-error type, the output-folder rules, argument types and number formatting."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

__all__ = ["CliError", "default_out", "fresh_dir", "positive_int", "nonnegative_int", "positive_float",
           "human_number"]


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


def _number(kind, test, what):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    parse.__name__ = what  # argparse names the type in its messages
    parse.__doc__ = f"""An argparse type: the text as {what}, else an ``ArgumentTypeError`` saying what arrived.

    Parameters
    ----------
    text : str
        The argument as given.

    Returns
    -------
    {kind.__name__}
    """
    return parse


#: argparse types that refuse a bad value before the command starts (exit status 2, one line).
positive_int = _number(int, lambda v: v > 0, "an integer > 0")
nonnegative_int = _number(int, lambda v: v >= 0, "an integer >= 0")
positive_float = _number(float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")


def human_number(x, digits: int = 4) -> str:
    """A float for people: ``digits`` significant digits, no ``-0`` and no ``1e-12`` residue of a zero.

    Examples
    --------
    >>> human_number(-1.56e-12), human_number(12.345678), human_number(None), human_number(3)
    ('0', '12.35', '-', '3')
    """
    if x is None:
        return "-"
    if isinstance(x, bool) or isinstance(x, int):
        return str(x)
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if abs(x) < 1e-9:
        return "0"
    return f"{x:.{digits}g}"
