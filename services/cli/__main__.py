"""``python -m jitterloop.services.cli``: the command line."""

import sys

from jitterloop.services.cli.main import main

sys.exit(main())
