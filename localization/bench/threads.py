"""Running a benchmark on a given number of numba threads."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numba


@contextlib.contextmanager
def numba_threads(count: int) -> Iterator[int]:
    """Run the block on ``count`` numba threads (at most the ``NUMBA_NUM_THREADS`` the process started with), and
    restore the calling thread's count afterwards; yields the count set."""
    before = numba.get_num_threads()
    # numba.config sets its NUMBA_* attributes at import time, which mypy cannot see.
    count = min(count, numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    numba.set_num_threads(count)
    try:
        yield count
    finally:
        numba.set_num_threads(before)
