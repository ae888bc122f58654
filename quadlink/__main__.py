"""``python -m quadlink`` = the ``quadlink`` command."""

import sys

from quadlink.cli import main

sys.exit(main())
