"""``python -m keylfd.cli``: the ``keylfd`` command without the installed script."""

import sys

from keylfd.cli import main

sys.exit(main())
