"""``python -m jitterloop``: the command line."""

import sys

from jitterloop.services.cli import main

sys.exit(main())
