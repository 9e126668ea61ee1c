import sys

from services.tracker.node import main

sys.exit(main())
