"""``python -m swarm_gym.calibrate``."""

import sys

from swarm_gym.calibrate.cli import main

sys.exit(main())
