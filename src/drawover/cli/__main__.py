"""``python -m drawover.cli``: the same as the ``drawover`` command."""

import sys

from drawover.cli import main

sys.exit(main())
