"""``python -m localization.ros [--ros-args ...]``: run the particle_filter node."""

import sys

from localization.ros.node import main

sys.exit(main())
