"""Run a grid into a store: configurations in lockstep groups, resumable, across worker processes.

A grid is cut into :class:`GroupTask` s: GAIL runs that share an environment, a depth and
``access_to_expert`` (so their data sizes match) advance together through
:func:`gailjax.algorithms.gail.gail_group`, 16 at a time by default; every GAIL task of an
environment has the same buffer capacity and tree depth padding, so they share one compiled
program set; the BC baselines of an
environment form one task. A task is self-contained and serialisable (:meth:`GroupTask.to_dict`
/ :meth:`GroupTask.from_dict`, plain JSON): :func:`run_task` needs nothing else and returns the
store rows, so tasks can run in worker processes here (``workers``, the ``"local"`` engine) or
on a Ray cluster (``engine="ray"``, :mod:`gailjax.sweep.ray_engine`). Either way the driver alone
writes the store, one row per run as its task returns; a task that raises is recorded in the
store's error log (:meth:`Store.append_error`) by the same code path on both engines, and the
sweep goes on.

Evaluation is :mod:`gailjax.protocol`'s, in one batched call per task: one shared test set of
100 expert episodes per environment (the test-set stream of ``test_seed``) for fidelity, and
each tree's evaluation episodes from its run's evaluation stream (BC replicates each on their
own), so no episode an algorithm trained or selected on is measured on. Every run index gives
every algorithm the same expert episodes (the ``expert_data`` key of its seed).

``lockstep=False`` gives the reference runner: the same code with groups of one, one
configuration after another.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import json
import multiprocessing
import os
import signal
import socket
import threading
import time
import traceback
import warnings
from collections import defaultdict
from collections.abc import Iterator

import numpy as np
from tqdm.auto import tqdm

from gailjax import cache, discriminator, protocol
from gailjax.algorithms import GAILConfig, algorithm, behavioural_cloning
from gailjax.algorithms.gail import disc_input_dim, gail_group
from gailjax.checks import check_episodes
from gailjax.envs import make
from gailjax.errors import GailjaxError
from gailjax.experts.zoo import zoo_expert
from gailjax.provenance import versions
from gailjax.sweep.grid import ALGORITHMS, OPTION_NAMES, RunSpec
from gailjax.sweep.store import Store

TEST_SEED = 0  # the sweep's shared expert test set: protocol.expert_test_set(env, expert, 0)
N_TEST_EPISODES = 100
GROUP_SIZE = 16
# XLA's single-thread flags for the workers (Eigen's products on one thread). They do not confine
# a process to one core on jax 0.10's CPU runtime: the local engine pins each worker to one CPU
# (_on_one_cpu), which does
WORKER_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
ENGINES = ("local", "ray")


@dataclasses.dataclass(frozen=True)
class GroupTask:
    """Runs that advance in lockstep, with every setting they need: a unit of work."""

    algorithm: str  # "gail" or "bc"
    env: str
    specs: tuple[RunSpec, ...]
    n_eval_episodes: int = 100
    gail_settings: tuple[tuple[str, object], ...] = ()  # GAILConfig fields, sorted by name
    pad_depth: int = 3  # trees are compiled padded to this depth (shared compiled code)
    capacity: int = 0  # GAIL's expert buffer rows (shared compiled code); 0: what the runs need
    test_seed: int = TEST_SEED
    n_test_episodes: int = N_TEST_EPISODES

    @property
    def key(self) -> str:
        return f"{self.specs[0].key}+{len(self.specs) - 1}"

    def to_dict(self) -> dict:
        return {
            "algorithm": self.algorithm,
            "env": self.env,
            "specs": [s.to_dict() for s in self.specs],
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
            specs=tuple(RunSpec.from_dict(s) for s in d["specs"]),
            n_eval_episodes=int(d["n_eval_episodes"]),
            gail_settings=tuple(sorted(d["gail_settings"].items())),
            pad_depth=int(d["pad_depth"]),
            capacity=int(d.get("capacity", 0)),
            test_seed=int(d["test_seed"]),
            n_test_episodes=int(d["n_test_episodes"]),
        )

    @property
    def settings(self) -> dict:
        """What besides its spec makes each row of this task (:func:`sweep_settings`)."""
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
            return 100.0 * len(self.specs)
        if self.algorithm != "gail":  # run one after another inside the task
            return 3000.0 * len(self.specs)
        steps = make(self.env).max_steps
        access = self.specs[0].options.access_to_expert
        return len(self.specs) * (steps * (6.0 if access else 1.0) + 1500.0)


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
    specs,
    *,
    n_eval_episodes: int = 100,
    group_size: int = GROUP_SIZE,
    lockstep: bool = True,
    **gail_settings,
) -> list[GroupTask]:
    """Cut ``specs`` into tasks, largest first. ``lockstep=False``: one run per task."""
    if group_size < 1:
        raise GailjaxError(f"group_size: expected >= 1, got {group_size}")
    check_episodes(n_eval_episodes, "n_eval_episodes")
    GAILConfig(**gail_settings)  # unknown or invalid settings fail here, not in a worker
    size = group_size if lockstep else 1
    settings = tuple(sorted(gail_settings.items()))
    pad_depth = max((s.depth for s in specs), default=1)
    capacity: dict[str, int] = defaultdict(int)  # per env: the largest any GAIL run needs
    for spec in specs:
        if spec.algorithm == "gail":
            config = GAILConfig(**{**gail_settings, **spec.options._asdict()})
            need = config.expert_capacity(make(spec.env).max_steps)
            capacity[spec.env] = max(capacity[spec.env], need)
    buckets: dict[tuple, list[RunSpec]] = defaultdict(list)
    for spec in specs:
        if spec.algorithm == "gail":
            buckets[("gail", spec.env, spec.depth, spec.options.access_to_expert)].append(spec)
        elif spec.algorithm in ALGORITHMS:
            buckets[(spec.algorithm, spec.env)].append(spec)
        else:
            raise GailjaxError(f"algorithm: expected one of {ALGORITHMS}, got {spec.algorithm!r}")
    tasks = [
        GroupTask(
            algorithm=key[0],
            env=key[1],
            specs=tuple(members[i : i + size]),
            n_eval_episodes=n_eval_episodes,
            gail_settings=settings,
            pad_depth=pad_depth,
            capacity=capacity[key[1]] if key[0] == "gail" else 0,
        )
        for key, members in buckets.items()
        for i in range(0, len(members), size)
    ]
    return sorted(tasks, key=lambda t: -t.cost_estimate())


# --- one task -------------------------------------------------------------------------------------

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
    """The task's extractions, in the order of its specs."""
    settings = dict(task.gail_settings)
    if task.algorithm == "gail":
        members = [
            (GAILConfig(depth=s.depth, **s.options._asdict(), **settings), s.seed)
            for s in task.specs
        ]
        return gail_group(
            task.env, expert, members, pad_depth=task.pad_depth, capacity=task.capacity or None
        )
    if task.algorithm == "bc":
        # the paper's baselines: the very expert episode GAIL's run trains on (the same seed),
        # one tree per replicate, differing by scikit-learn's random_state
        return [
            behavioural_cloning(
                task.env,
                expert,
                depth=s.depth,
                n_expert_episodes=settings.get("n_expert_episodes", GAILConfig.n_expert_episodes),
                pairing=settings.get("pairing", GAILConfig.pairing),
                seed=s.seed,
                random_state=s.seed + s.replicate,
            )
            for s in task.specs
        ]
    # DAgger, VIPER, AggreVaTe with their defaults, one after another
    run = algorithm(task.algorithm).run
    return [run(task.env, expert, depth=s.depth, seed=s.seed) for s in task.specs]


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
        [protocol.evaluation_key(s.seed, s.replicate) for s in task.specs],
        _test_set(task, expert),
        n_episodes=task.n_eval_episodes,
        pairing=extractions[0].config.get("pairing", "state"),
        pad_depth=task.pad_depth,
    )
    seconds = (time.perf_counter() - started) / len(task.specs)
    run_versions = versions()
    rows = []
    for spec, ex, ev in zip(task.specs, extractions, evaluations, strict=True):
        rows.append(
            {
                "key": spec.key,
                "protocol": protocol.PROTOCOL_VERSION,
                "config": spec.to_dict(),
                "seed": spec.seed,
                "metrics": {**ev.record.to_dict(), **extraction_metrics(ex)},
                # every setting the algorithm ran with (defaults included), and what it chose
                "algorithm_config": json.loads(json.dumps(ex.config, default=str)),
                "n_eval_episodes": task.n_eval_episodes,
                # with the key, everything that makes this row: a resume checks it
                "sweep_settings": task.settings,
                "disc_flops": _disc_flops(ex, make(task.env).obs_dim),
                "seconds": seconds,  # the run's share of its task's wall time
                "group": {"key": task.key, "size": len(task.specs)},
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
        "keys": [s.key for s in task.specs],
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


# --- a whole grid ---------------------------------------------------------------------------------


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


def run_grid(
    specs,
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
    """Run every spec not yet in ``store``; returns how many rows it wrote. Safe to kill and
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
        raise GailjaxError(f"engine: expected one of {ENGINES}, got {engine!r}")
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
            specs, store, workers, progress, {**plan_options, **gail_settings}, engine, address
        )


def _run_grid(
    specs,
    store: Store,
    workers: int,
    progress: bool,
    plan_options: dict,
    engine: str = "local",
    address: str | None = None,
) -> int:
    finished = store.finished_keys()
    todo = [s for s in specs if s.key not in finished]
    tasks = plan(todo, **plan_options)
    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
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
            failed += len(task.specs)
            bar.set_postfix(failed=failed)
        else:
            # rows are written here only, after their task returned: a task retried after its
            # worker died reports once; a key already written is never written again
            for row in outcome["rows"]:
                if row["key"] not in written:
                    store.append(row)
                    written.add(row["key"])
        bar.update(len(task.specs))

    if engine == "ray":
        from gailjax.sweep import ray_engine

        outcomes = ray_engine.outcomes(tasks, workers, address)
    else:
        outcomes = _local_outcomes(tasks, workers)
    try:
        for task, outcome in outcomes:
            finish(task, outcome)
    finally:
        outcomes.close()  # stops the engine's workers (and a Ray instance it started)
        bar.close()
    return len(written) - len(finished)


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


def _local_outcomes(tasks, workers: int) -> Iterator[tuple[GroupTask, dict]]:
    """``(task, outcome)`` as tasks finish: in this process (``workers == 1``) or in one
    spawned single-process pool per worker. Each worker runs its own list (see
    :func:`schedule`) and, when that is done, takes tasks from the list with the most work left
    (:func:`_next_task`). Worker ``w`` runs on one CPU, the ``w``-th of this process's (in
    turn, if there are more workers than CPUs). Stealing is there because the cost estimates
    are rough: a worker whose list was overestimated would otherwise sit idle while another
    still has work (``benchmarks/sweep.py`` compares a pass with the best packing of its
    tasks' measured times)."""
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


def check_protocol(store: Store) -> None:
    """A store's rows must all come from this evaluation protocol: numbers measured under
    another are not comparable, and resuming would mix them."""
    old = [r["key"] for r in store.rows() if r.get("protocol") != protocol.PROTOCOL_VERSION]
    if old:
        raise GailjaxError(
            f"{store.path}: {len(old)} rows (e.g. {old[0]!r}) were measured under another "
            f"evaluation protocol than this gailjax's (version {protocol.PROTOCOL_VERSION}); "
            "sweep into a new folder, or delete the old runs.jsonl"
        )


def sweep_settings(
    n_eval_episodes: int,
    gail_settings: dict,
    test_seed: int = TEST_SEED,
    n_test_episodes: int = N_TEST_EPISODES,
) -> dict:
    """Everything besides a run's spec (its key) that changes the run's row: its evaluation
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


def settings_difference(theirs, ours, *, them: str = "the rows", us: str = "this grid") -> str:
    """``"n_eval_episodes: 3 in the rows, 6 in this grid; [gail] epochs: ..."``: each setting
    where two :func:`sweep_settings` differ (``None``: settings not recorded)."""

    def flat(settings) -> dict:
        if not isinstance(settings, dict):
            return {"settings": "not recorded" if settings is None else settings}
        out = {}
        for name, value in settings.items():
            if name == "gail" and isinstance(value, dict):
                out.update({f"[gail] {k}": v for k, v in value.items()})
            else:
                out[name] = value
        return out

    a, b = flat(theirs), flat(ours)
    missing = "(not set)"
    return "; ".join(
        f"{name}: {a.get(name, missing)!r} in {them}, {b.get(name, missing)!r} in {us}"
        for name in sorted(set(a) | set(b))
        if a.get(name, missing) != b.get(name, missing)
    )


def check_settings(store: Store, settings: dict) -> None:
    """Every row of ``store`` must have been made with ``settings`` (:func:`sweep_settings`):
    a run key names a run's spec only, so a resume with other settings would keep rows made
    the old way beside rows made the new way. A folder holds the rows of one set of settings;
    rows an earlier gailjax wrote do not record theirs, and are refused too."""
    rows = store.rows()
    unrecorded = [r["key"] for r in rows if "sweep_settings" not in r]
    if unrecorded:
        raise GailjaxError(
            f"{store.path}: {len(unrecorded)} rows (e.g. {unrecorded[0]!r}) do not record the "
            "settings they were made with (an earlier gailjax wrote them: its run keys left out "
            "n_eval_episodes and the [gail] settings), so a resume could mix them with rows "
            "made otherwise; sweep into a new --out (`gailjax tables` still reads this folder)"
        )
    other = [r for r in rows if r["sweep_settings"] != settings]
    if other:
        difference = settings_difference(other[0]["sweep_settings"], settings)
        raise GailjaxError(
            f"{store.path}: {len(other)} rows (e.g. {other[0]['key']!r}) were made with other "
            f"settings than this grid's ({difference}); a resume would mix the two: sweep into "
            "a new --out, or give the grid the folder's settings"
        )


def check_same_settings(path, rows: list[dict]) -> None:
    """The rows of one table must share their settings (:func:`sweep_settings`; rows of an
    earlier gailjax, which recorded none, go together): other numbers are not comparable."""
    first = rows[0].get("sweep_settings") if rows else None
    other = next((r for r in rows if r.get("sweep_settings") != first), None)
    if other is not None:
        difference = settings_difference(
            first, other.get("sweep_settings"), them=repr(rows[0]["key"]), us=repr(other["key"])
        )
        raise GailjaxError(
            f"{path}: its rows were made with different settings ({difference}); tables of "
            "them would mix numbers that are not comparable: keep each set of settings in its "
            "own folder"
        )
