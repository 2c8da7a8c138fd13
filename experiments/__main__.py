"""``python -m experiments``: the ``racelab`` command."""

import sys

from experiments.cli import main

sys.exit(main())
