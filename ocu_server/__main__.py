"""``python -m ocu_server`` = the ``ocu-sim`` command."""

import sys

from ocu_server.cli import main

sys.exit(main())
