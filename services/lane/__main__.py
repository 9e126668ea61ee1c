"""python -m services.lane: the lane detector service."""

import sys

from services.lane.node import main

sys.exit(main())
