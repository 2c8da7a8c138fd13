"""CARMEN robot logs as replayable datasets: ``racelab import-carmen LOG --out DIR``.

- :mod:`experiments.carmen.log`: a strict streaming reader of CARMEN logs (gzip or plain) into typed records.
- :mod:`experiments.carmen.odometry`: the raw odometry of a SLAM-corrected log, rebuilt from its ODOM lines.
- :mod:`experiments.carmen.clock`: a monotonic clock for stamps that go backwards or repeat.
- :mod:`experiments.carmen.mapping`: a log-odds occupancy grid from the corrected poses and ranges.
- :mod:`experiments.carmen.dataset`: the import itself, writing ``DIR/bag`` (ROS 2, MCAP) and ``DIR/map.yaml``.
"""

from experiments.carmen.dataset import ImportSummary, import_carmen
from experiments.carmen.log import CarmenFormatError

__all__ = ["CarmenFormatError", "ImportSummary", "import_carmen"]
