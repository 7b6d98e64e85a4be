"""``python -m dsvb_pyro <command> [options]``: see :mod:`dsvb_pyro.cli.dispatch`."""

import sys

from .cli.dispatch import main

sys.exit(main())
