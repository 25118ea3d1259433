"""``python -m can_paddles``: run the emulated paddle-wheel drives standalone."""

import sys

from .cli import main

sys.exit(main())
