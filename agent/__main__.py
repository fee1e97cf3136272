"""``python -m agent``: run one agent process."""

import sys

from agent.process import main

sys.exit(main())
