"""``python -m coupling.cli``."""

import sys

from coupling.cli import main

sys.exit(main())
