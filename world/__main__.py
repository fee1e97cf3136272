"""``python -m world``: run the world process."""

import sys

from world.process import main

sys.exit(main())
