"""Run many closed-loop runs in parallel into atomic, resumable run folders: the engine of sweeps and the suite.

A *task* is a small picklable object with

- ``name``: its folder's name under ``runs_dir``;
- ``run()``: runs it (in a worker process) and returns its :class:`~experiments.runner.EpisodeRecord`;
- ``about()``: a dict that says what it is (grid values, seed, log, ...), written into ``failed.json`` if it fails.

:func:`run_tasks` sends the unfinished tasks to local worker processes (``workers``, spawned) or to a Dask cluster
(``scheduler``, through ``dask.distributed``). Each worker returns its record and the parent writes it at once into
``runs_dir/<name>/`` through a temporary folder renamed into place, so a crash or Ctrl-C loses only the runs in
flight and running the same tasks again skips the finished ones. A task that raises is recorded in
``runs_dir/<name>/failed.json`` with its traceback and retried by the next invocation; the others go on.

A local worker whose process dies in a run (SIGKILL from the out-of-memory killer, a crash) costs that run only:
each local worker is a process pool of its own, so the other workers go on, and a new worker takes its place. The
lost run is run once more: ``retried.json`` in its folder says which worker it lost and why; a run that loses a
second worker fails, with the same ``lost`` list in its ``failed.json``. On Dask the scheduler moves the task of a
lost worker to another worker itself (``distributed.scheduler.allowed-failures`` times, then the run fails with
``KilledWorker``).

Local workers end with the process that started them (:func:`die_with_parent`) and share the cores: each run
computes on :func:`numba_threads` threads.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import json
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from experiments.results import dumps_json, read_metrics, write_atomically, write_run

FAILED_FILE = "failed.json"
"""In a run folder instead of the run's files: ``{..., "traceback"}`` of a run that raised (and ``lost``, below)."""
RETRIED_FILE = "retried.json"
"""In a finished run's folder when an attempt before lost its worker: ``{"lost": [{attempt, worker_pid, reason}]}``."""
DONE, FAILED, PENDING = "done", "failed", "pending"
RETRIED = "retried"
"""What :func:`run_tasks` tells ``progress`` of a run that lost its worker and is run again."""
LOSSES_TO_FAIL = 2
"""A run that loses this many workers in one invocation is recorded failed (it is tried again the next time)."""
WORKER_DIED = "killed (the out-of-memory killer sends SIGKILL) or crashed"


def run_status(run_dir):
    """``"done"`` (``metrics.json`` is there, written last), ``"failed"`` (``failed.json``) or ``"pending"``."""
    run_dir = Path(run_dir)
    if read_metrics(run_dir) is not None:
        return DONE
    if (run_dir / FAILED_FILE).is_file():
        return FAILED
    return PENDING


def lost_workers(run_dir):
    """The workers a finished or failed run lost on the way: ``[{"attempt", "worker_pid", "reason"}]``, or []."""
    run_dir = Path(run_dir)
    record = {DONE: RETRIED_FILE, FAILED: FAILED_FILE}.get(run_status(run_dir))
    if record is None:
        return []
    try:
        lost = json.loads((run_dir / record).read_text()).get("lost", [])
    except (OSError, ValueError, AttributeError):  # no record of a loss, or one that does not read
        return []
    return lost if isinstance(lost, list) else []


def numba_threads(workers=None, scheduler=None):
    """The numba threads each run computes on, so that the runs in parallel do not ask for more than the cores.

    Local workers share the cores this process may use (its CPU affinity, or fewer if ``NUMBA_NUM_THREADS`` says
    so): ``max(1, cores // workers)`` each. On Dask, whose workers may run several tasks at once in their threads, 1.
    """
    if scheduler is not None:
        return 1
    import numba

    cores = min(numba.config.NUMBA_NUM_THREADS, numba.config.NUMBA_DEFAULT_NUM_THREADS)
    return max(1, cores // (workers or 1))


def execute_task(task, threads=1):
    """Run one task in a worker on ``threads`` numba threads.

    Returns ``("done", record, metrics)`` or ``("failed", traceback text)``.
    """
    try:
        import numba

        numba.set_num_threads(threads)  # a setting of the calling thread: the one that runs the task
        record = task.run()
        return (DONE, record, record.metrics())
    except Exception:
        return (FAILED, traceback.format_exc())


def store_outcome(outcome, task, runs_dir, command=None, lost=()):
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
    lost : sequence of dict, optional
        The workers the run lost before this outcome (see :func:`lost_workers`).
    """
    runs_dir = Path(runs_dir)
    final = runs_dir / task.name
    temporary = runs_dir / f".{task.name}.tmp"
    shutil.rmtree(temporary, ignore_errors=True)
    if outcome[0] == DONE:
        _, record, metrics = outcome
        if lost:
            temporary.mkdir(parents=True)
            write_atomically(temporary / RETRIED_FILE, dumps_json({"lost": list(lost)}))
        write_run(record, metrics, temporary, command)
    else:
        temporary.mkdir(parents=True)
        failure = {**task.about(), "traceback": outcome[1], **({"lost": list(lost)} if lost else {})}
        write_atomically(temporary / FAILED_FILE, dumps_json(failure))
    shutil.rmtree(final, ignore_errors=True)
    temporary.rename(final)


def watch_parent(parent_pid, interval_s=1.0):
    """Start a daemon thread that ends this process as soon as its parent is no longer ``parent_pid``."""

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(interval_s)
        os._exit(1)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def die_with_parent(parent_pid):
    """Worker initializer: end this worker when the process that started it ends.

    A pool's parent that is killed (``kill -9``, the out-of-memory killer) cannot stop its workers; without this
    they would go on with the runs they hold, for nobody, next to the sweep or suite run again to resume. On Linux
    the kernel kills the worker as its parent ends (``PR_SET_PDEATHSIG``: strictly, as the parent's thread that
    started it ends; :func:`run_tasks` starts its workers from its own thread, which outlives them); everywhere,
    :func:`watch_parent` checks every second (and at once, for a parent that ended before the signal was set).
    """
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None).prctl(pr_set_pdeathsig, ctypes.c_ulong(signal.SIGKILL), 0, 0, 0)
    watch_parent(parent_pid)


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


class _Worker:
    """A local worker: a process pool of one, so that its process dying breaks only the run it holds."""

    def __init__(self):
        self.executor, self.close = make_executor(1)
        self._pid = self.executor.submit(os.getpid)

    def pid(self):
        """The worker process's id; None if it ended before telling."""
        told = self._pid.done() and self._pid.exception() is None
        return self._pid.result() if told else None


def _local_outcomes(tasks, workers, threads):
    """Run ``tasks`` on ``workers`` local processes, ``threads`` numba threads each; yield ``(task, outcome, lost)``.

    ``outcome`` is what :func:`execute_task` returned, or None for a run that lost its worker and is run again;
    ``lost`` lists the workers the run lost so far.
    """
    queue = collections.deque(tasks)
    lost = {task.name: [] for task in tasks}
    idle, running = [], {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                worker = idle.pop() if idle else _Worker()
                task = queue.popleft()
                running[worker.executor.submit(execute_task, task, threads)] = (task, worker)
            ended, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in ended:
                task, worker = running.pop(future)
                losses = lost[task.name]
                try:
                    outcome = future.result()
                except BrokenProcessPool:
                    worker.close()
                    pid = worker.pid()
                    reason = f"its worker process (pid {pid}) ended while running it: {WORKER_DIED}"
                    losses.append({"attempt": len(losses) + 1, "worker_pid": pid, "reason": reason})
                    if len(losses) < LOSSES_TO_FAIL:
                        queue.append(task)
                        yield task, None, losses
                        continue
                    pids = ", ".join(str(loss["worker_pid"]) for loss in losses)
                    outcome = (
                        FAILED,
                        f"lost its worker process in each of {len(losses)} attempts (pids {pids}): {WORKER_DIED}",
                    )
                except Exception:  # the task or its outcome did not pickle: the worker is fine
                    outcome = (FAILED, traceback.format_exc())
                    idle.append(worker)
                else:
                    idle.append(worker)
                yield task, outcome, losses
    finally:
        for worker in [*idle, *(worker for _, worker in running.values())]:
            worker.close()


def _dask_outcomes(tasks, scheduler):
    """Run ``tasks`` on the Dask cluster at ``scheduler``; yield ``(task, outcome, [])`` as each run ends."""
    executor, close = make_executor(scheduler=scheduler)
    try:
        futures = {executor.submit(execute_task, task): task for task in tasks}
        for future in concurrent.futures.as_completed(futures):
            try:
                outcome = future.result()
            except Exception:  # KilledWorker: the run took down too many workers; recorded, the others go on
                outcome = (FAILED, traceback.format_exc())
            yield futures[future], outcome, []
    finally:
        close()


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
        ``done`` counting the runs finished before too; ``status`` is ``"done"``, ``"failed"``, or ``"retried"``
        for a run that lost its worker and is run again.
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
    if scheduler is None:
        outcomes = _local_outcomes(todo, workers or 1, numba_threads(workers))
    else:
        outcomes = _dask_outcomes(todo, scheduler)
    with contextlib.closing(outcomes):
        for task, outcome, lost in outcomes:
            if outcome is None:
                if progress is not None:
                    progress(done, total, task.name, RETRIED)
                continue
            store_outcome(outcome, task, runs_dir, command, lost)
            statuses[task.name] = outcome[0]
            done += 1
            if progress is not None:
                progress(done, total, task.name, outcome[0])
    return statuses
