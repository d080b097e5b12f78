"""``python -m ragstereo.cli`` (what ``torchrun -m`` starts)."""

import sys

from ragstereo.cli import main

sys.exit(main())
