"""Run the node's latency benchmark, :mod:`localization.ros.bench.latency`: ``python -m localization.ros.bench``."""

import sys

from localization.ros.bench.latency import main

sys.exit(main())
