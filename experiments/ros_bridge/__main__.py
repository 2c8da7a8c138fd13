"""``python -m experiments.ros_bridge [--ros-args ...]``: run the racesim_bridge node."""

import sys

from experiments.ros_bridge.node import main

sys.exit(main())
