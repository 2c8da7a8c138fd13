"""Run many closed-loop runs in parallel into atomic, resumable run folders: the engine of sweeps and the suite.

A *task* is a small picklable object with

- ``name``: its folder's name under ``runs_dir``;
- ``run()``: runs it (in a worker process) and returns its :class:`~experiments.runner.EpisodeRecord`;
- ``about()``: a dict that says what it is (grid values, seed, log, ...), written into ``failed.json`` if it fails.

:func:`run_tasks` sends the unfinished tasks to a local pool of spawned processes (``workers``) or to a Dask cluster
(``scheduler``, through ``dask.distributed``). Each worker returns its record and the parent writes it at once into
``runs_dir/<name>/`` through a temporary folder renamed into place, so a crash or Ctrl-C loses only the runs in
flight and running the same tasks again skips the finished ones. A task that raises is recorded in
``runs_dir/<name>/failed.json`` with its traceback and retried by the next invocation; the others go on.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import shutil
import signal
import sys
import traceback
from pathlib import Path

from experiments.results import METRICS_FILE, dumps_json, write_atomically, write_run

FAILED_FILE = "failed.json"
"""In a run folder instead of the run's files: ``{..., "traceback"}`` of a run that raised."""
DONE, FAILED, PENDING = "done", "failed", "pending"


def run_status(run_dir):
    """``"done"`` (``metrics.json`` is there, written last), ``"failed"`` (``failed.json``) or ``"pending"``."""
    run_dir = Path(run_dir)
    if (run_dir / METRICS_FILE).is_file():
        return DONE
    if (run_dir / FAILED_FILE).is_file():
        return FAILED
    return PENDING


def execute_task(task):
    """Run one task in a worker; returns ``("done", record, metrics)`` or ``("failed", traceback text)``."""
    try:
        import numba

        numba.set_num_threads(1)  # one run per core: a parallel kernel would fight the other workers
        record = task.run()
        return (DONE, record, record.metrics())
    except Exception:
        return (FAILED, traceback.format_exc())


def store_outcome(outcome, task, runs_dir, command=None):
    """Write a finished or failed run into ``runs_dir/<task.name>`` through a temporary folder and a rename.

    Parameters
    ----------
    outcome : tuple
        What :func:`execute_task` returned.
    task : object
        The task (its ``name`` and ``about()``).
    runs_dir : path
    command : list of str, optional
        The command for the run's manifest (default: ``sys.argv``).
    """
    runs_dir = Path(runs_dir)
    final = runs_dir / task.name
    temporary = runs_dir / f".{task.name}.tmp"
    shutil.rmtree(temporary, ignore_errors=True)
    if outcome[0] == DONE:
        _, record, metrics = outcome
        write_run(record, metrics, temporary, command)
    else:
        temporary.mkdir(parents=True)
        write_atomically(temporary / FAILED_FILE, dumps_json({**task.about(), "traceback": outcome[1]}))
    shutil.rmtree(final, ignore_errors=True)
    temporary.rename(final)


def die_with_parent(parent_pid):
    """Worker initializer: end this worker when the process that started it ends (Linux; elsewhere nothing).

    A pool's parent that is killed (``kill PID``, the out-of-memory killer) cannot stop its workers; without this
    they would go on with the runs they hold, for nobody, next to the suite or sweep run again to resume.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent ended before the line above
        os.kill(os.getpid(), signal.SIGTERM)


def make_executor(workers=None, scheduler=None):
    """A concurrent.futures executor and the function that closes it.

    A local pool of ``workers`` spawned processes (each ended with its parent: :func:`die_with_parent`), or, with
    a ``scheduler`` address, the executor of a ``dask.distributed`` client of that cluster.
    """
    if scheduler is not None:
        from distributed import Client

        client = Client(scheduler)
        executor = client.get_executor(pure=False)

        def close():
            executor.shutdown(wait=True)
            client.close()

        return executor, close
    context = multiprocessing.get_context("spawn")
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=workers or 1, mp_context=context, initializer=die_with_parent, initargs=(os.getpid(),)
    )
    return pool, lambda: pool.shutdown(wait=True, cancel_futures=True)


def is_finished(task, runs_dir):
    """Whether ``runs_dir/<task.name>`` holds the task's finished run (the default test of :func:`run_tasks`)."""
    return run_status(Path(runs_dir) / task.name) == DONE


def run_tasks(tasks, runs_dir, workers=None, scheduler=None, progress=None, command=None, finished=is_finished):
    """Run every task that is not finished yet, in parallel, each into ``runs_dir/<name>``.

    Parameters
    ----------
    tasks : sequence
        Tasks (see the module docstring), submitted in this order; their names must be distinct.
    runs_dir : path
        Created if needed.
    workers : int, optional
        Local processes (default 1); ignored with ``scheduler``.
    scheduler : str, optional
        A Dask scheduler address, ``tcp://host:8786``.
    progress : callable, optional
        Called as ``progress(done, total, name, status)`` after each run (and once at the start with name None),
        ``done`` counting the runs finished before too.
    command : list of str, optional
        The command for the runs' manifests.
    finished : callable, optional
        ``finished(task, runs_dir)``: whether a task's run is there already and is skipped.

    Returns
    -------
    dict of str to str
        The status of each task run by this call (``"done"`` or ``"failed"``), by name.
    """
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    names = [task.name for task in tasks]
    if len(set(names)) != len(names):
        raise ValueError(f"tasks with the same name: {sorted({n for n in names if names.count(n) > 1})}")
    todo = [task for task in tasks if not finished(task, runs_dir)]
    total, done = len(tasks), len(tasks) - len(todo)
    statuses = {}
    if progress is not None:
        progress(done, total, None, None)
    if not todo:
        return statuses
    executor, close = make_executor(workers, scheduler)
    try:
        futures = {executor.submit(execute_task, task): task for task in todo}
        for future in concurrent.futures.as_completed(futures):
            task = futures[future]
            try:
                outcome = future.result()
            except Exception:  # the worker itself died (killed, out of memory): record it and go on
                outcome = (FAILED, traceback.format_exc())
            store_outcome(outcome, task, runs_dir, command)
            statuses[task.name] = outcome[0]
            done += 1
            if progress is not None:
                progress(done, total, task.name, outcome[0])
    finally:
        close()
    return statuses
