"""The sweep's task model: a grid cut into :class:`GroupTask` s, and how one task runs.

A grid is cut into :class:`GroupTask` s: GAIL runs that share an environment, a depth and
``access_to_expert`` (so their data sizes match) advance together through
:func:`gailjax.algorithms.gail.gail_group`, 16 at a time by default; every GAIL task of an
environment has the same buffer capacity and tree depth padding, so they share one compiled
program set; the BC baselines of an environment form one task. A task is self-contained and
serialisable (:meth:`GroupTask.to_dict` / :meth:`GroupTask.from_dict`, plain JSON):
:func:`run_task` needs nothing else and returns the store rows, so an engine
(:mod:`gailjax.sweep.local`, :mod:`gailjax.sweep.ray_engine`) can run it anywhere;
:func:`attempt_task` turns an exception into the error record the driver logs, the one path
for a failed task on every engine.

Evaluation is :mod:`gailjax.protocol`'s, in one batched call per task: one shared test set of
100 expert episodes per environment (the test-set stream of ``test_seed``) for fidelity, and
each tree's evaluation episodes from its run's evaluation stream (BC replicates each on their
own), so no episode an algorithm trained or selected on is measured on. Every run index gives
every algorithm the same expert episodes (the ``expert_data`` key of its seed).

``lockstep=False`` gives the reference runner: the same code with groups of one, one
configuration after another.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
import traceback
from collections import defaultdict

import numpy as np

from gailjax import discriminator, protocol
from gailjax.algorithms import GAILConfig, algorithm
from gailjax.algorithms.gail import disc_input_dim, gail_group
from gailjax.checks import check_episodes
from gailjax.envs import make
from gailjax.errors import GailjaxError
from gailjax.experts.zoo import zoo_expert
from gailjax.provenance import versions
from gailjax.sweep.grid import ALGORITHMS, OPTION_NAMES, GridRun

TEST_SEED = 0  # the sweep's shared expert test set: protocol.expert_test_set(env, expert, 0)


N_TEST_EPISODES = 100


GROUP_SIZE = 16


@dataclasses.dataclass(frozen=True)
class GroupTask:
    """Runs that advance in lockstep, with every setting they need: a unit of work."""

    algorithm: str  # "gail" or "bc"
    env: str
    runs: tuple[GridRun, ...]
    n_eval_episodes: int = 100
    gail_settings: tuple[tuple[str, object], ...] = ()  # GAILConfig fields, sorted by name
    pad_depth: int = 3  # trees are compiled padded to this depth (shared compiled code)
    capacity: int = 0  # GAIL's expert buffer rows (shared compiled code); 0: what the runs need
    test_seed: int = TEST_SEED
    n_test_episodes: int = N_TEST_EPISODES

    @property
    def key(self) -> str:
        return f"{self.runs[0].key}+{len(self.runs) - 1}"

    def to_dict(self) -> dict:
        return {
            "algorithm": self.algorithm,
            "env": self.env,
            "specs": [s.to_dict() for s in self.runs],
            "n_eval_episodes": self.n_eval_episodes,
            "gail_settings": dict(self.gail_settings),
            "pad_depth": self.pad_depth,
            "capacity": self.capacity,
            "test_seed": self.test_seed,
            "n_test_episodes": self.n_test_episodes,
        }

    @classmethod
    def from_dict(cls, d: dict) -> GroupTask:
        return cls(
            algorithm=d["algorithm"],
            env=d["env"],
            runs=tuple(GridRun.from_dict(s) for s in d["specs"]),
            n_eval_episodes=int(d["n_eval_episodes"]),
            gail_settings=tuple(sorted(d["gail_settings"].items())),
            pad_depth=int(d["pad_depth"]),
            capacity=int(d.get("capacity", 0)),
            test_seed=int(d["test_seed"]),
            n_test_episodes=int(d["n_test_episodes"]),
        )

    @property
    def settings(self) -> dict:
        """What besides its runs makes each row of this task (:func:`sweep_settings`)."""
        return sweep_settings(
            self.n_eval_episodes, dict(self.gail_settings), self.test_seed, self.n_test_episodes
        )

    @property
    def program(self) -> tuple:
        """What fixes this task's compiled programs: tasks with the same program reuse them (a
        GAIL task's depth and options are traced or padded, its capacity the env's)."""
        return (self.algorithm, self.env, self.capacity)

    def cost_estimate(self) -> float:
        """Relative work, for scheduling: expert-data size (GAIL with access to the expert
        grows it ~6-fold on average) plus a fixed part per run."""
        if self.algorithm == "bc":
            return 100.0 * len(self.runs)
        if self.algorithm != "gail":  # run one after another inside the task
            return 3000.0 * len(self.runs)
        steps = make(self.env).max_steps
        access = self.runs[0].options.access_to_expert
        return len(self.runs) * (steps * (6.0 if access else 1.0) + 1500.0)


def schedule(tasks, workers: int) -> list[list[GroupTask]]:
    """Split ``tasks`` into one ordered list per worker: tasks sharing a compiled program stay
    on one worker where the balance allows (each worker compiles fewer programs), and the
    workers' estimated loads are balanced (largest first, onto the least loaded)."""
    by_program: dict[tuple, list[GroupTask]] = defaultdict(list)
    for task in tasks:
        by_program[task.program].append(task)
    total = sum(t.cost_estimate() for t in tasks)
    share = total / max(workers, 1)
    # whole programs while they fit a worker's share, single tasks of the others
    units = []
    for program_tasks in by_program.values():
        cost = sum(t.cost_estimate() for t in program_tasks)
        units += [program_tasks] if cost <= share else [[t] for t in program_tasks]
    units.sort(key=lambda u: -sum(t.cost_estimate() for t in u))
    lists: list[list[GroupTask]] = [[] for _ in range(workers)]
    loads = [0.0] * workers
    for unit in units:
        w = loads.index(min(loads))
        lists[w] += unit
        loads[w] += sum(t.cost_estimate() for t in unit)
    for worker_tasks in lists:  # largest first within a worker: the tail is short tasks
        worker_tasks.sort(key=lambda t: -t.cost_estimate())
    return [w for w in lists if w]


def plan(
    grid_runs,
    *,
    n_eval_episodes: int = 100,
    group_size: int = GROUP_SIZE,
    lockstep: bool = True,
    **gail_settings,
) -> list[GroupTask]:
    """Cut ``grid_runs`` into tasks, largest first. ``lockstep=False``: one run per task."""
    if group_size < 1:
        raise GailjaxError(f"group_size: expected >= 1, got {group_size}")
    check_episodes(n_eval_episodes, "n_eval_episodes")
    GAILConfig(**gail_settings)  # unknown or invalid settings fail here, not in a worker
    size = group_size if lockstep else 1
    settings = tuple(sorted(gail_settings.items()))
    pad_depth = max((s.depth for s in grid_runs), default=1)
    capacity: dict[str, int] = defaultdict(int)  # per env: the largest any GAIL run needs
    for grid_run in grid_runs:
        if grid_run.algorithm == "gail":
            config = GAILConfig(**{**gail_settings, **grid_run.options._asdict()})
            need = config.expert_capacity(make(grid_run.env).max_steps)
            capacity[grid_run.env] = max(capacity[grid_run.env], need)
    buckets: dict[tuple, list[GridRun]] = defaultdict(list)
    for grid_run in grid_runs:
        if grid_run.algorithm == "gail":
            buckets[
                ("gail", grid_run.env, grid_run.depth, grid_run.options.access_to_expert)
            ].append(grid_run)
        elif grid_run.algorithm in ALGORITHMS:
            buckets[(grid_run.algorithm, grid_run.env)].append(grid_run)
        else:
            raise GailjaxError(
                f"algorithm: expected one of {ALGORITHMS}, got {grid_run.algorithm!r}"
            )
    tasks = [
        GroupTask(
            algorithm=key[0],
            env=key[1],
            runs=tuple(members[i : i + size]),
            n_eval_episodes=n_eval_episodes,
            gail_settings=settings,
            pad_depth=pad_depth,
            capacity=capacity[key[1]] if key[0] == "gail" else 0,
        )
        for key, members in buckets.items()
        for i in range(0, len(members), size)
    ]
    return sorted(tasks, key=lambda t: -t.cost_estimate())


_EXPERTS: dict[str, object] = {}


_TEST_SETS: dict[tuple, object] = {}


def _expert(env: str):
    """The zoo expert of ``env`` (loaded once per process)."""
    if env not in _EXPERTS:
        _EXPERTS[env] = zoo_expert(env)
    return _EXPERTS[env]


def _test_set(task: GroupTask, expert):
    """The sweep's shared expert test set of the task's env (made once per process)."""
    which = (task.env, task.test_seed, task.n_test_episodes)
    if which not in _TEST_SETS:
        _TEST_SETS[which] = protocol.expert_test_set(
            task.env, expert, task.test_seed, task.n_test_episodes
        )
    return _TEST_SETS[which]


def extract_task(task: GroupTask, expert) -> list:
    """The task's extractions, in the order of its runs."""
    settings = dict(task.gail_settings)
    if task.algorithm == "gail":
        members = [
            (GAILConfig(depth=s.depth, **s.options._asdict(), **settings), s.seed)
            for s in task.runs
        ]
        return gail_group(
            task.env, expert, members, pad_depth=task.pad_depth, capacity=task.capacity or None
        )
    run = algorithm(task.algorithm).run
    return [run(task.env, expert, run_config(s, settings), seed=s.seed) for s in task.runs]


def _bc_from_grid(grid_run: GridRun, settings: dict) -> dict:
    """The paper's baselines: the very expert episodes GAIL's run trains on (the same seed and
    [gail]'s n_expert_episodes and pairing), one tree per replicate, differing by
    scikit-learn's random_state."""
    return {
        "n_expert_episodes": settings.get("n_expert_episodes", GAILConfig.n_expert_episodes),
        "pairing": settings.get("pairing", GAILConfig.pairing),
        "random_state": grid_run.seed + grid_run.replicate,
    }


def _defaults_from_grid(grid_run: GridRun, settings: dict) -> dict:
    """DAgger, VIPER, AggreVaTe: their own defaults."""
    return {}


# algorithm -> what the grid's settings give its config besides its own table (the config
# class and the function that runs it: gailjax.algorithms.algorithm(name))
_FROM_GRID = {
    "bc": _bc_from_grid,
    "dagger": _defaults_from_grid,
    "viper": _defaults_from_grid,
    "aggrevate": _defaults_from_grid,
}


def run_config(grid_run: GridRun, settings: dict):
    """The config one non-GAIL run of a sweep runs with: the grid's pruning ([gail]'s
    ccp_alpha; the paper preset: 0.013, every algorithm's), what :data:`_FROM_GRID` gives
    the algorithm, then the algorithm's own table (``grid_run.settings``) over them, and the
    run's depth."""
    pruning = {"ccp_alpha": settings["ccp_alpha"]} if "ccp_alpha" in settings else {}
    config = algorithm(grid_run.algorithm).config
    given = {
        **pruning,
        **_FROM_GRID[grid_run.algorithm](grid_run, settings),
        **dict(grid_run.settings),
    }
    return config.build(**given, depth=grid_run.depth)


def run_task(task: GroupTask | dict) -> list[dict]:
    """Extract and evaluate every run of ``task``; returns the store rows, in the task's order."""
    if isinstance(task, dict):
        task = GroupTask.from_dict(task)
    started = time.perf_counter()
    expert = _expert(task.env)
    extractions = extract_task(task, expert)
    evaluations = protocol.evaluate_trees(
        task.env,
        expert,
        extractions,
        [protocol.evaluation_key(s.seed, s.replicate) for s in task.runs],
        _test_set(task, expert),
        n_episodes=task.n_eval_episodes,
        pairing=extractions[0].config.get("pairing", "state"),
        pad_depth=task.pad_depth,
    )
    seconds = (time.perf_counter() - started) / len(task.runs)
    run_versions = versions()
    rows = []
    for grid_run, ex, ev in zip(task.runs, extractions, evaluations, strict=True):
        rows.append(
            {
                "key": grid_run.key,
                "protocol": protocol.PROTOCOL_VERSION,
                "config": grid_run.to_dict(),
                "seed": grid_run.seed,
                "metrics": {**ev.record.to_dict(), **extraction_metrics(ex)},
                # every setting the algorithm ran with (defaults included), and what it chose
                "algorithm_config": json.loads(json.dumps(ex.config, default=str)),
                "n_eval_episodes": task.n_eval_episodes,
                # with the key, everything that makes this row: a resume checks it
                "sweep_settings": task.settings,
                "disc_flops": _disc_flops(ex, make(task.env).obs_dim),
                "seconds": seconds,  # the run's share of its task's wall time
                "group": {"key": task.key, "size": len(task.runs)},
                "versions": run_versions,
            }
        )
    return rows


def attempt_task(task: GroupTask | dict) -> dict:
    """:func:`run_task` that reports an exception instead of raising it: ``{"rows": rows}`` or
    ``{"error": record}`` (see :func:`error_record`). What every engine runs in its workers, so
    a task that raises is one code path in the driver, whatever the engine."""
    try:
        return {"rows": run_task(task)}
    except Exception as err:
        return {"error": error_record(task, err)}


def error_record(task: GroupTask | dict, err: BaseException) -> dict:
    """What the store's error log keeps of a failed task: its key, its runs' keys, its whole
    configuration (:meth:`GroupTask.to_dict`), the error and its traceback, where it ran."""
    if isinstance(task, dict):
        task = GroupTask.from_dict(task)
    return {
        "key": task.key,
        "keys": [s.key for s in task.runs],
        "config": task.to_dict(),
        "error": f"{type(err).__name__}: {err}",
        "traceback": "".join(traceback.format_exception(err)),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def extraction_metrics(extraction) -> dict:
    """What a row records of the extraction itself, beside the protocol's evaluation: the size
    of its data and tree, the return of the expert episodes it trained on (the paper's columns
    H, I), and the selection-episode return of the tree it chose (what the comparison table
    chooses GAIL's options on, never the reported evaluation)."""
    returns = np.asarray(extraction.expert_data_returns, np.float64)
    chosen = extraction.selected.reward
    return {
        "n_expert_pairs": extraction.n_expert_pairs,
        # leaves after merging same-action siblings (every fit's: gailjax.pruning), the
        # tree's real decisions; rows of gailjax before that counted the raw fit's leaves
        "n_leaves": extraction.arrays.n_leaves,
        "training_expert_reward": {
            "mean": float(returns.mean()),
            "std": float(returns.std()),
            "n_episodes": int(returns.size),
        },
        "selection_reward": None if chosen is None else chosen.mean,
    }


def _disc_flops(extraction, obs_dim: int) -> float:
    """Discriminator training FLOPs of a GAIL run: rows x steps x FLOPs per row and step."""
    if extraction.algorithm != "gail":
        return 0.0
    rows = sum(h["disc_train_rows"] for h in extraction.history)
    per_row = discriminator.flops_per_row_step(disc_input_dim(obs_dim))
    return float(rows * extraction.config["disc_steps"] * per_row)


def sweep_settings(
    n_eval_episodes: int,
    gail_settings: dict,
    test_seed: int = TEST_SEED,
    n_test_episodes: int = N_TEST_EPISODES,
) -> dict:
    """Everything besides a run's grid_run (its key) that changes the run's row: its evaluation
    episodes, the fidelity test set, and every GAIL setting a grid may give in ``[gail]``,
    defaults included (so a grid that spells out a default has the settings of one that does
    not; BC runs read ``n_expert_episodes`` and ``pairing`` from them). Plain JSON, as each row
    records it (``sweep_settings``)."""
    gail = GAILConfig(**gail_settings).to_dict()
    for name in ("depth", *OPTION_NAMES):  # the grid's, part of each run's key
        gail.pop(name)
    settings = {
        "n_eval_episodes": n_eval_episodes,
        "test_seed": test_seed,
        "n_test_episodes": n_test_episodes,
        "gail": gail,
    }
    return json.loads(json.dumps(settings, sort_keys=True))
