"""Run a grid into a store: the driver. Resumable, on either engine.

The driver plans the runs the store does not hold yet into tasks
(:mod:`gailjax.sweep.tasks`), hands them to an engine (:data:`ENGINES`: the local one,
:mod:`gailjax.sweep.local`, or Ray, :mod:`gailjax.sweep.ray_engine`; each one
``outcomes(tasks, workers, ...)`` function) and alone writes the store, one row per run as
its task returns; a task that raises is recorded in the store's error log
(:meth:`Store.append_error`) by the same code path on both engines, and the sweep goes on.
Before any work, the store's own checks (:mod:`gailjax.sweep.store`) refuse rows of another
protocol or other settings.
"""

from __future__ import annotations

import warnings

from tqdm.auto import tqdm

from gailjax.errors import GailjaxError
from gailjax.sweep import local
from gailjax.sweep.store import Store, check_protocol, check_settings
from gailjax.sweep.tasks import GROUP_SIZE, GroupTask, plan, sweep_settings


def _ray_outcomes(tasks, workers: int, address: str | None):
    from gailjax.sweep import ray_engine  # Ray is an extra: imported where it is used

    return ray_engine.outcomes(tasks, workers, address)


# each engine's one function: (tasks, workers, address) -> (task, outcome) as tasks finish
ENGINES = {
    "local": lambda tasks, workers, address: local.outcomes(tasks, workers),
    "ray": _ray_outcomes,
}


def run_grid(
    grid_runs,
    store: Store,
    *,
    n_eval_episodes: int = 100,
    workers: int = 1,
    group_size: int = GROUP_SIZE,
    lockstep: bool = True,
    progress: bool = True,
    engine: str = "local",
    address: str | None = None,
    **gail_settings,
) -> int:
    """Run every grid run not yet in ``store``; returns how many rows it wrote. Safe to kill and
    rerun.

    Each finished task's rows are appended (fsync'd) as soon as it returns, by this process
    only. ``engine="local"``: ``workers > 1`` runs tasks in that many spawned processes, each on
    one CPU. ``engine="ray"``: one Ray task per group (see
    :mod:`gailjax.sweep.ray_engine`), on a local Ray instance of ``workers`` CPUs, or on the
    cluster at ``address`` (``"auto"``, ``"HOST:PORT"``, ``"ray://..."``). A task that raises
    is recorded in the store's error log and the others go on; its runs have no row, so the
    next sweep retries them (:meth:`Store.failed` lists them).
    """
    if workers < 1:
        raise GailjaxError(f"workers: expected >= 1, got {workers}")
    if engine not in ENGINES:
        raise GailjaxError(f"engine: expected one of {tuple(ENGINES)}, got {engine!r}")
    if address is not None and engine != "ray":
        raise GailjaxError(f"address: only for engine 'ray' (got engine {engine!r})")
    if engine == "ray":
        from gailjax.sweep import ray_engine

        ray_engine.import_ray()  # not installed: say how, before touching the store
    with store.lock():
        for message in store.repair():
            warnings.warn(f"{message}; that run will be recomputed", stacklevel=2)
        check_protocol(store)
        check_settings(store, sweep_settings(n_eval_episodes, gail_settings))
        plan_options = dict(
            n_eval_episodes=n_eval_episodes, group_size=group_size, lockstep=lockstep
        )
        return _run_grid(
            grid_runs, store, workers, progress, {**plan_options, **gail_settings}, engine, address
        )


def _run_grid(
    grid_runs,
    store: Store,
    workers: int,
    progress: bool,
    plan_options: dict,
    engine: str = "local",
    address: str | None = None,
) -> int:
    finished = store.finished_keys()
    todo = [s for s in grid_runs if s.key not in finished]
    tasks = plan(todo, **plan_options)
    bar = tqdm(
        total=len(grid_runs),
        initial=len(grid_runs) - len(todo),
        unit="run",
        disable=not progress,
        smoothing=0.0,
        desc="sweep",
    )
    written, failed = set(finished), 0

    def finish(task: GroupTask, outcome: dict) -> None:
        nonlocal failed
        if "error" in outcome:  # the one path for a failed task, whatever the engine
            store.append_error(outcome["error"])
            failed += len(task.runs)
            bar.set_postfix(failed=failed)
        else:
            # rows are written here only, after their task returned: a task retried after its
            # worker died reports once; a key already written is never written again
            for row in outcome["rows"]:
                if row["key"] not in written:
                    store.append(row)
                    written.add(row["key"])
        bar.update(len(task.runs))

    outcomes = ENGINES[engine](tasks, workers, address)
    try:
        for task, outcome in outcomes:
            finish(task, outcome)
    finally:
        outcomes.close()  # stops the engine's workers (and a Ray instance it started)
        bar.close()
    return len(written) - len(finished)
