"""python -m services.sim: the simulator service (run it with .venv-sim/bin/python)."""

import sys

from services.sim.node import main

sys.exit(main())
