import sys

from drawover.cli import main

sys.exit(main())
