"""``python -m jitterloop.services.cli``: the command line."""

import sys

from jitterloop.services.cli.main import main

__all__: list[str] = []

if __name__ == "__main__":
    sys.exit(main())
