"""The local engine: a grid's tasks in this process or in spawned worker processes, one CPU each.

:func:`outcomes` yields ``(task, outcome)`` as tasks finish (an outcome is
:func:`~gailjax.sweep.tasks.attempt_task`'s: rows, or an error record). Workers never outlive
the driver (:func:`exit_with_parent`), ignore Ctrl-C (the driver answers it), start with
:data:`WORKER_XLA_FLAGS`, and steal work from the busiest list once their own is done.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Iterator

from gailjax import cache
from gailjax.sweep.tasks import GroupTask, attempt_task, error_record, schedule

# XLA's single-thread flags for the workers (Eigen's products on one thread). They do not confine
# a process to one core on jax 0.10's CPU runtime: the local engine pins each worker to one CPU
# (_on_one_cpu), which does
WORKER_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def _worker_init(driver_pid: int) -> None:
    # XLA_FLAGS must be in a worker's environment when it starts (see _worker_environment):
    # importing gailjax imports gymnax, which makes arrays, and so starts the CPU backend,
    # before an initializer could set them
    exit_with_parent(driver_pid)
    if os.environ.get(cache.ENV_DIR):  # the driver uses the cache (it set the folder)
        cache.enable()


def exit_with_parent(parent_pid: int, interval: float = 0.5) -> None:
    """End this (worker) process as soon as ``parent_pid`` is no longer its parent: a worker
    never outlives its sweep, however the driver ended (``kill -9`` included, where no cleanup
    of the driver's runs). A daemon thread polls the parent pid, which becomes another process
    (init or a subreaper) the moment the parent dies."""

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="gailjax-exit-with-parent", daemon=True).start()


@contextlib.contextmanager
def _worker_environment():
    """The environment worker processes start with: :data:`WORKER_XLA_FLAGS` unless the user
    set ``XLA_FLAGS``, and SIGINT ignored; this process's are restored.

    Ctrl-C reaches every process of the terminal's group: the driver alone answers it (it stops
    its workers, says how many runs are stored, and exits 130), where a worker would print a
    traceback of its own. An ignored signal stays ignored across ``exec``, so a worker ignores
    it from its first instruction (the block only starts processes: a Ctrl-C in it is lost)."""
    ignore = threading.current_thread() is threading.main_thread()  # signal's rule
    interrupt = signal.signal(signal.SIGINT, signal.SIG_IGN) if ignore else None
    flags = "XLA_FLAGS" not in os.environ
    if flags:
        os.environ["XLA_FLAGS"] = WORKER_XLA_FLAGS
    try:
        yield
    finally:
        if flags:
            os.environ.pop("XLA_FLAGS", None)
        if ignore:
            signal.signal(signal.SIGINT, interrupt)


@contextlib.contextmanager
def _on_one_cpu(worker: int):
    """Processes started inside this block run on one CPU of this process's set, chosen by
    ``worker`` in turn (a new process inherits the starting thread's CPU mask).

    XLA's CPU runtime sizes its thread pool by the CPUs a process may use, and no flag
    confines it (``WORKER_XLA_FLAGS`` alone left a worker at 1.86 CPU seconds per second).
    Unpinned, each of N workers runs N threads on N cores, and they contend; pinned, each runs
    its own (``benchmarks/sweep.py --quick`` measures both, with identical rows). Threads this
    thread starts inside
    the block (the pool's manager and queue feeder threads) keep the one CPU for their lives;
    they only wait on pipes."""
    if not hasattr(os, "sched_setaffinity"):  # not Linux: the OS places them
        yield
        return
    mask = os.sched_getaffinity(0)
    cpus = sorted(mask)
    os.sched_setaffinity(0, {cpus[worker % len(cpus)]})
    try:
        yield
    finally:
        os.sched_setaffinity(0, mask)


IN_FLIGHT_PER_WORKER = 2  # one running, one queued behind it: a worker never waits on the driver


def _next_task(lists: list[list[GroupTask]], worker: int) -> GroupTask | None:
    """The next task for ``worker``: the front of its own list (largest first, as
    :func:`schedule` ordered it), or, once that is empty, the back of the list with the most
    estimated work left (its smallest task: the least work moved away from the programs that
    worker has compiled). None when every list is empty."""
    if lists[worker]:
        return lists[worker].pop(0)
    busiest = max(lists, key=lambda ts: sum(t.cost_estimate() for t in ts))
    return busiest.pop() if busiest else None


def outcomes(tasks, workers: int) -> Iterator[tuple[GroupTask, dict]]:
    """``(task, outcome)`` as tasks finish: in this process (``workers == 1``) or in one
    spawned single-process pool per worker. Each worker runs its own list (see
    :func:`schedule`) and, when that is done, takes tasks from the list with the most work left
    (:func:`_next_task`). Worker ``w`` runs on one CPU, the ``w``-th of this process's (in
    turn, if there are more workers than CPUs). Stealing is there because the cost estimates
    are rough: a worker whose list was overestimated would otherwise sit idle while another
    still has work (``benchmarks/sweep.py`` compares a pass with the best packing of its
    tasks' measured times). Long because the pools, the lists, the stealing and the clean-up
    share the workers' state for the life of the generator."""
    if workers == 1:
        for task in tasks:
            yield task, attempt_task(task)
        return
    context = multiprocessing.get_context("spawn")
    lists = schedule(tasks, workers)
    pools = [
        concurrent.futures.ProcessPoolExecutor(
            1, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
        )
        for _ in lists
    ]
    running: dict[concurrent.futures.Future, tuple[GroupTask, int]] = {}
    broken: set[int] = set()  # workers whose process died: nothing more is sent to them

    def feed(worker: int) -> None:
        """Keep ``worker`` supplied while tasks are left and its process lives."""
        while worker not in broken and (
            sum(w == worker for _, w in running.values()) < IN_FLIGHT_PER_WORKER
        ):
            task = _next_task(lists, worker)
            if task is None:
                return
            try:
                future = pools[worker].submit(attempt_task, task.to_dict())
            except concurrent.futures.BrokenExecutor:  # its process died meanwhile
                broken.add(worker)
                lists[worker].insert(0, task)  # left for a living worker to take
                return
            running[future] = (task, worker)

    try:
        with _worker_environment():  # a pool starts its process at its first submit
            for worker in range(len(pools)):
                with _on_one_cpu(worker):
                    feed(worker)
        while running:
            done, _ = concurrent.futures.wait(
                running, return_when=concurrent.futures.FIRST_COMPLETED
            )
            finished = []
            for future in done:
                task, worker = running.pop(future)
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died (a broken pool): its task failed
                    outcome = {"error": error_record(task, err)}
                    if isinstance(err, concurrent.futures.BrokenExecutor):
                        broken.add(worker)
                finished.append((task, outcome))
            for worker in range(len(pools)):  # before yielding: no worker waits on the store
                feed(worker)
            if not running:  # every process died: what is left fails, for a rerun to retry
                dead = RuntimeError("every sweep worker process died before this task ran")
                finished += [(t, {"error": error_record(t, dead)}) for ts in lists for t in ts]
            yield from finished
    except BaseException:  # Ctrl-C, or the driver stopped early: not after the running tasks
        for pool in pools:
            _stop_workers(pool)
        raise
    finally:
        for pool in pools:
            pool.shutdown(cancel_futures=True)


def _stop_workers(pool) -> None:
    """End ``pool``'s worker processes now (their tasks' rows are not written: the next sweep
    runs them). Python 3.14's ``terminate_workers``; before it, the pool's own processes."""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()
