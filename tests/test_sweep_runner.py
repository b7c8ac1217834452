"""The lockstep sweep runner: tasks are self-contained, lockstep equals one-by-one, a real
sweep killed with SIGKILL resumes with nothing lost, duplicated or corrupt."""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gailjax.sweep import GridRun, Store, paper_grid, paper_table
from gailjax.sweep.runner import run_grid
from gailjax.sweep.tasks import plan

FAST = dict(epochs=2, disc_steps=10)
GRID_TOML = (
    'envs = ["MountainCar-v0"]\ndepths = [1]\nruns = [0]\n'
    "options = [[false, false, false, false], [true, true, true, true]]\n"
    "bc_replicates = 1\nn_eval_episodes = 5\n[gail]\nepochs = 2\ndisc_steps = 10\n"
)


def _strip(row):
    """A row without what legitimately differs between two runs of the same spec."""
    return {k: v for k, v in row.items() if k not in ("seconds", "group", "metrics")}


def _flat(d, prefix=""):
    """Nested metrics as one flat dict of numbers (None and strings compared exactly)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif isinstance(v, list):
            out.update({f"{prefix}{k}[{i}]": x for i, x in enumerate(v)})
        else:
            out[f"{prefix}{k}"] = v
    return out


def _same_run(a, b):
    """The same configuration, tree size and data; metrics equal to float32 summation order
    (a batched and an unbatched mean may differ in the last bit)."""
    assert _strip(a) == _strip(b), a["key"]
    fa, fb = _flat(a["metrics"]), _flat(b["metrics"])
    numbers = {k for k, v in fa.items() if isinstance(v, float)}
    assert {k: v for k, v in fa.items() if k not in numbers} == {
        k: v for k, v in fb.items() if k not in numbers
    }, a["key"]
    assert {k: fa[k] for k in numbers} == pytest.approx({k: fb[k] for k in numbers}, rel=1e-6)
    for name in ("n_expert_pairs", "n_leaves"):
        assert a["metrics"][name] == b["metrics"][name], a["key"]


def test_plan_groups_by_env_depth_and_access_largest_first():
    tasks = plan(paper_grid(), n_eval_episodes=100)
    gail = [t for t in tasks if t.algorithm == "gail"]
    assert len(gail) == 3 * 3 * 2 and all(len(t.runs) == 16 for t in gail)
    for t in gail:
        assert len({(s.env, s.depth, s.options[1]) for s in t.runs}) == 1
    # one program set per environment: every GAIL task of an env has the buffer of the
    # largest (access to the expert: 1 + 10 epochs x 1 episode of max_steps rows)
    assert len({t.program for t in gail}) == 3
    assert {t.env: t.capacity for t in gail}["CartPole-v1"] == 11 * 500
    bc = [t for t in tasks if t.algorithm == "bc"]
    assert sum(len(t.runs) for t in bc) == 54 and all(len(t.runs) <= 16 for t in bc)
    others = [t for t in tasks if t.algorithm in ("dagger", "viper", "aggrevate")]
    assert len(others) == 9 and all(len({s.env for s in t.runs}) == 1 for t in others)
    assert sorted(s.key for t in tasks for s in t.runs) == sorted(s.key for s in paper_grid())
    costs = [t.cost_estimate() for t in tasks]
    assert costs == sorted(costs, reverse=True)
    assert gail[0].env == "CartPole-v1" and gail[0].runs[0].options[1]  # access: the heaviest
    # sequential: one run per task, the same runs
    singles = plan(paper_grid(), lockstep=False)
    assert len(singles) == 288 + 54 + 54 and all(len(t.runs) == 1 for t in singles)
    with pytest.raises(TypeError):
        plan(paper_grid(), depht=2)  # a misspelt GAIL setting fails before any work


def test_an_idle_worker_takes_the_smallest_task_of_the_busiest_list():
    from gailjax.sweep.local import _next_task
    from gailjax.sweep.tasks import schedule

    tasks = plan(paper_grid(), n_eval_episodes=100)
    lists = schedule(tasks, 2)
    assert sorted(t.key for ts in lists for t in ts) == sorted(t.key for t in tasks)
    own = list(lists[0])
    taken = [_next_task(lists, 0) for _ in own]
    assert taken == own and lists[0] == []  # its own list first, in schedule's order
    other = list(lists[1])
    assert _next_task(lists, 0) is other[-1]  # then the busiest list's last (smallest) task
    assert lists[1] == other[:-1]
    while _next_task(lists, 1) is not None:
        pass
    assert lists == [[], []] and _next_task(lists, 0) is None


def test_lockstep_rows_equal_one_by_one_rows(tmp_path):
    grid_runs = [s for s in paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=(0,))]
    access = [s for s in grid_runs if s.algorithm == "gail" and s.options[1]]
    # a group of 3 (the first run alone first, to resume) + BC; access[0] has no cost option:
    # alone it compiles without the cost code, in the group with it switched off
    grid_runs = [access[1], access[0], access[2]] + [s for s in grid_runs if s.algorithm == "bc"][
        :1
    ]
    lockstep, single = Store(tmp_path / "lockstep"), Store(tmp_path / "single")
    assert run_grid(grid_runs[:1], lockstep, n_eval_episodes=5, progress=False, **FAST) == 1
    # resumes: only the rest runs, then nothing
    assert run_grid(grid_runs, lockstep, n_eval_episodes=5, progress=False, **FAST) == 3
    assert run_grid(grid_runs, lockstep, n_eval_episodes=5, progress=False, **FAST) == 0
    run_grid(grid_runs, single, n_eval_episodes=5, progress=False, lockstep=False, **FAST)
    by_key = {r["key"]: r for r in single.rows()}
    rows = lockstep.rows()
    assert len(rows) == len(grid_runs) and max(r["group"]["size"] for r in rows) > 1
    for row in rows:
        _same_run(row, by_key[row["key"]])
        assert row["versions"]["jax"] and row["versions"]["scikit-learn"]
        assert row["versions"]["gailjax"] and row["seed"] == GridRun.from_dict(row["config"]).seed
        assert 0.0 <= row["metrics"]["fidelity_expert_states"] <= 1.0
        assert row["metrics"]["trajectory_similarity"] >= 0.0
    table = paper_table(rows, "MountainCar-v0")
    assert len(table) == 3 and not math.isnan(table[0]["J"])  # BC columns filled


# slow: a real CLI sweep killed and resumed (~40 s); the default run keeps the store's kill -9
# test (test_sweep_store.py) and the CLI resume (test_cli_sweep_grid_file_resume_and_tables)
@pytest.mark.slow
def test_kill_9_a_real_sweep_then_resume(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID_TOML)
    out = tmp_path / "sweep"
    command = [
        sys.executable, "-m", "gailjax", "sweep", "--grid", str(grid), "--out", str(out),
        "--workers", "1", "--group-size", "1",
    ]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = Store(out)
    deadline = time.time() + 240
    while time.time() < deadline and not store.rows() and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # a real signal, mid-sweep
    proc.wait()
    partial = store.rows()
    assert 1 <= len(partial) < 3, "kill the sweep after its first run and before its last"
    run = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert f"ran {3 - len(partial)} runs" in run.stderr  # only what was missing
    rows = store.rows()
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)) == 3  # 2 GAIL + 1 BC, nothing twice
    lines = store.path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) - 1 == 3  # nothing torn or corrupt
    assert [r["key"] for r in rows[: len(partial)]] == [r["key"] for r in partial]
    # the resumed sweep equals an uninterrupted one, row for row
    fresh = Store(tmp_path / "fresh")
    grid_runs = [GridRun.from_dict(r["config"]) for r in rows]
    run_grid(grid_runs, fresh, n_eval_episodes=5, progress=False, lockstep=False, **FAST)
    by_key = {r["key"]: r for r in fresh.rows()}
    for row in rows:
        _same_run(row, by_key[row["key"]])


def _xla_flags_at_start():
    """XLA_FLAGS as this process was started with (/proc/self/environ: the exec-time environment)."""
    pairs = Path("/proc/self/environ").read_bytes().decode(errors="replace").split("\0")
    return dict(p.split("=", 1) for p in pairs if "=" in p).get("XLA_FLAGS")


def test_workers_start_with_the_worker_xla_flags_and_the_driver_keeps_its_environment(monkeypatch):
    import concurrent.futures
    import multiprocessing

    from gailjax.sweep.local import WORKER_XLA_FLAGS, _worker_environment

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    context = multiprocessing.get_context("spawn")
    handler = signal.getsignal(signal.SIGINT)
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        with _worker_environment():
            future = pool.submit(_xla_flags_at_start)
        assert "XLA_FLAGS" not in os.environ and signal.getsignal(signal.SIGINT) is handler
        # there from the start: set later, it would come after gymnax's import started the backend
        assert future.result() == WORKER_XLA_FLAGS
        # Ctrl-C is the driver's to answer: a worker ignores it from its start (issue 34)
        assert pool.submit(signal.getsignal, signal.SIGINT).result() == signal.SIG_IGN


def test_a_driver_interrupted_mid_sweep_stops_its_workers_at_once(monkeypatch):
    import concurrent.futures

    from gailjax.sweep import local as runner

    stopped = []

    class Interrupted:
        """A worker pool whose first task's result is a Ctrl-C in the driver."""

        def __init__(self, *args, **kwargs):
            pass

        def submit(self, fn, *args):
            done = concurrent.futures.Future()
            done.set_exception(KeyboardInterrupt())
            return done

        def terminate_workers(self):
            stopped.append(self)

        def shutdown(self, cancel_futures=False):
            pass

    monkeypatch.setattr(runner.concurrent.futures, "ProcessPoolExecutor", Interrupted)
    tasks = plan(paper_grid(envs=("MountainCar-v0",), depths=(1,)), n_eval_episodes=5)
    with pytest.raises(KeyboardInterrupt):
        list(runner.outcomes(tasks, 2))
    assert len(stopped) == 2  # not left to finish their running tasks


ONE_CPU_EACH = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs Linux CPU masks and at least 2 CPUs",
)


@ONE_CPU_EACH
def test_each_sweep_worker_starts_on_its_own_cpu_and_the_driver_keeps_its_cpus(monkeypatch):
    import concurrent.futures

    from gailjax.sweep import local as runner

    starts = []  # the driver thread's CPU mask when each worker's process would start

    class Recording:
        """A worker pool that records the mask at its first submit (when a real pool starts
        its process, which inherits that mask) and finishes every task at once."""

        def __init__(self, *args, **kwargs):
            self.started = False

        def submit(self, fn, *args):
            if not self.started:
                starts.append(os.sched_getaffinity(0))
                self.started = True
            done = concurrent.futures.Future()
            done.set_result({"rows": []})
            return done

        def shutdown(self, cancel_futures=False):
            pass

    monkeypatch.setattr(runner.concurrent.futures, "ProcessPoolExecutor", Recording)
    before = os.sched_getaffinity(0)
    cpus = sorted(before)
    tasks = plan(paper_grid(envs=("MountainCar-v0",), depths=(1, 2, 3)), n_eval_episodes=5)
    workers = len(cpus) + 1  # one more than the CPUs: the first CPU again
    outcomes = list(runner.outcomes(tasks, workers))
    assert sorted(t.key for t, _ in outcomes) == sorted(t.key for t in tasks)
    assert starts == [{c} for c in cpus] + [{cpus[0]}]
    assert os.sched_getaffinity(0) == before


@ONE_CPU_EACH
def test_a_process_started_on_one_cpu_keeps_that_cpu():
    import concurrent.futures
    import multiprocessing

    from gailjax.sweep.local import _on_one_cpu

    before = os.sched_getaffinity(0)
    cpus = sorted(before)
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=context) as pool:
        with _on_one_cpu(1):  # the pool starts its process at this first submit
            future = pool.submit(os.sched_getaffinity, 0)
        assert os.sched_getaffinity(0) == before
        assert future.result() == {cpus[1]}
        assert pool.submit(os.sched_getaffinity, 0).result() == {cpus[1]}  # still, later
