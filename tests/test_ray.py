"""Sweeps on Ray (gailjax.sweep.ray_engine): on a real local Ray instance, shared by the module's
tests (2 CPUs), a tiny grid gives the local engine's rows, a SIGKILLed Ray worker is retried
with every row written once, a SIGKILLed driver resumes from the store; a task that raises is
logged and the others finish (on either engine: one code path).

The default run's Ray test sweeps BC trees only (a GAIL group compiles for ~15-40 s in each
fresh Ray worker on this 2-core machine); the same check with GAIL groups, the driver SIGKILL
and the two-node cluster are behind ``slow``."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest
from test_sweep_runner import FAST, _same_run

from gailjax import cli
from gailjax.errors import GailjaxError
from gailjax.sweep import Store, paper_grid, ray_engine
from gailjax.sweep import tasks as runner_module
from gailjax.sweep.runner import run_grid

ray = pytest.importorskip("ray")

TASK_TITLE = b"ray::gailjax_task"  # the process title Ray gives a worker running our task


def _tiny_grid(gail: bool = False):
    """MountainCar-v0, depth 1, run 0: three BC trees (one task each with group_size=1); with
    ``gail``, two GAIL runs with access to the expert too (one lockstep group of 2)."""
    grid_runs = paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=(0,), bc_replicates=3)
    access = [s for s in grid_runs if s.algorithm == "gail" and s.options[1]][:2] if gail else []
    return access + [s for s in grid_runs if s.algorithm == "bc"]


SWEEP = dict(n_eval_episodes=5, progress=False, **FAST)


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray instance for the module (2 CPUs); its GCS address for other drivers."""
    with warnings.catch_warnings():  # Ray forks and execs its processes: not JAX's concern
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


def _parent(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat[stat.rindex(")") + 2 :].split()[1])


def _task_pids() -> list[int]:
    """This test's Ray workers running a gailjax task (by the title Ray sets): processes
    descending from this one (the module's Ray instance), no one else's."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            if not Path(f"/proc/{entry}/cmdline").read_bytes().startswith(TASK_TITLE):
                continue
            pid = int(entry)
            while pid > 1 and pid != os.getpid():
                pid = _parent(pid)
        except (OSError, ValueError):
            continue
        if pid == os.getpid():
            pids.append(int(entry))
    return pids


# first: it compiles the BC programs in this process, which the next test's local sweep reuses
def test_a_task_that_raises_is_logged_and_the_others_finish(tmp_path, monkeypatch, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'envs = ["MountainCar-v0"]\ndepths = [1]\nruns = [0]\noptions = []\n'
        "bc_replicates = 3\nn_eval_episodes = 5\n"
    )
    out = tmp_path / "sweep"
    extract = runner_module.extract_task

    def broken(task, expert):
        if task.runs[0].replicate == 1:
            raise RuntimeError("a broken group")
        return extract(task, expert)

    monkeypatch.setattr(runner_module, "extract_task", broken)
    argv = ["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1", "--group-size", "1"]
    assert cli.main(argv) == 1  # the sweep went on, and says it failed
    err = capsys.readouterr().err
    assert "1 runs failed" in err and "errors.jsonl" in err and "ran 2 runs" in err
    store = Store(out)
    assert sorted(r["config"]["replicate"] for r in store.rows()) == [0, 2]
    [record] = store.errors()
    assert record["keys"] == [record["config"]["specs"][0]["key"]] == list(store.failed())
    assert record["config"]["specs"][0]["replicate"] == 1 and record["key"].endswith("+0")
    assert "RuntimeError: a broken group" in record["error"]
    assert "in broken" in record["traceback"]  # where it was raised
    assert cli.main(["tables", str(out)]) == 0
    assert "1 runs failed" in capsys.readouterr().err
    # a rerun retries the failed run (it has no row), and only it
    monkeypatch.setattr(runner_module, "extract_task", extract)
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "ran 1 runs" in err and "failed" not in err
    assert len(store.rows()) == 3 and not store.failed()
    assert len(store.errors()) == 1  # the log keeps the history


def _kill_a_worker_mid_sweep(grid_runs, store, group_size: int) -> tuple[list[int], int]:
    """Sweep ``grid_runs`` on the module's Ray in a thread and SIGKILL the first worker seen
    running a task: (the pids killed, the rows the sweep says it wrote)."""
    killed, result = [], {}
    sweep = threading.Thread(
        target=lambda: result.update(
            ran=run_grid(grid_runs, store, engine="ray", group_size=group_size, **SWEEP)
        )
    )
    sweep.start()
    deadline = time.time() + 240
    while not killed and sweep.is_alive() and time.time() < deadline:
        for pid in _task_pids():
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
            break
        time.sleep(0.01)
    sweep.join(timeout=600)
    return killed, result.get("ran")


def _check_ray_rows(grid_runs, tmp_path, group_size: int) -> None:
    local = Store(tmp_path / "local")
    assert run_grid(grid_runs, local, workers=1, group_size=group_size, **SWEEP) == len(grid_runs)
    store = Store(tmp_path / "ray")
    killed, ran = _kill_a_worker_mid_sweep(grid_runs, store, group_size)
    assert killed, "no Ray worker was seen running a task"
    assert ran == len(grid_runs)
    lines = store.path.read_bytes().split(b"\n")
    keys = [json.loads(line)["key"] for line in lines[:-1]]
    assert sorted(keys) == sorted(s.key for s in grid_runs)  # every run exactly once
    assert not store.errors() and not store.failed()
    by_key = {r["key"]: r for r in local.rows()}
    for row in store.rows():  # the retried task too
        _same_run(row, by_key[row["key"]])
    assert ray.is_initialized()  # a Ray the caller started is left running


def test_ray_rows_equal_local_rows_with_a_worker_killed_mid_task(ray_cluster, tmp_path):
    _check_ray_rows(_tiny_grid(), tmp_path, group_size=1)


@pytest.mark.slow
def test_ray_gail_rows_equal_local_rows_with_a_worker_killed_mid_task(ray_cluster, tmp_path):
    _check_ray_rows(_tiny_grid(gail=True), tmp_path, group_size=2)


@pytest.mark.slow
def test_ray_driver_killed_mid_sweep_resumes_from_the_store(ray_cluster, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'envs = ["MountainCar-v0", "CartPole-v1"]\ndepths = [1]\nruns = [0]\noptions = []\n'
        "bc_replicates = 2\nn_eval_episodes = 5\n"
    )
    out = tmp_path / "sweep"
    command = [
        sys.executable, "-m", "gailjax", "sweep", "--grid", str(grid), "--out", str(out),
        "--engine", "ray", "--address", ray_cluster, "--group-size", "1",
    ]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = Store(out)
    deadline = time.time() + 240
    while time.time() < deadline and not store.rows() and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # the driver, mid-sweep
    proc.wait()
    partial = store.rows()
    assert 1 <= len(partial) < 4, "kill the driver after its first task and before its last"
    # Ray ends the dead driver's workers: none outlives its sweep
    deadline = time.time() + 30
    while _task_pids() and time.time() < deadline:
        time.sleep(0.1)
    assert not _task_pids()
    run = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"ran {4 - len(partial)} runs" in run.stderr  # only what was missing
    keys = [r["key"] for r in store.rows()]
    assert len(keys) == len(set(keys)) == 4
    assert len(store.path.read_bytes().split(b"\n")) == 5  # 4 lines, nothing torn or twice
    assert ray.is_initialized()  # the cluster the driver joined is still up


def test_task_lists_are_dealt_over_the_nodes_by_their_cpus():
    class FakeRay:
        @staticmethod
        def nodes():
            return [
                {"NodeID": "a", "Alive": True, "Resources": {"CPU": 2.0}},
                {"NodeID": "b", "Alive": True, "Resources": {"CPU": 2.0}},
                {"NodeID": "dead", "Alive": False, "Resources": {"CPU": 8.0}},
                {"NodeID": "no-cpu", "Alive": True, "Resources": {}},
            ]

    assert ray_engine._node_of_each_list(FakeRay, 4) == ["a", "b", "a", "b"]
    assert ray_engine._node_of_each_list(FakeRay, 5) == ["a", "b", "a", "b", "a"]
    FakeRay.nodes = staticmethod(lambda: [{"NodeID": "a", "Alive": True, "Resources": {"CPU": 2}}])
    assert ray_engine._node_of_each_list(FakeRay, 2) == [None, None]  # one node: Ray places


TWO_NODES = """
import json, sys
from ray.cluster_utils import Cluster
from gailjax import cache
from gailjax.sweep import Store, paper_grid
from gailjax.sweep.runner import run_grid
cache.enable()
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
cluster.add_node(num_cpus=1)
cluster.wait_for_nodes()
grid_runs = paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=(0,), bc_replicates=4)
grid_runs = [s for s in grid_runs if s.algorithm == "bc"]
try:
    ran = run_grid(grid_runs, Store(sys.argv[1]), engine="ray", address=cluster.address,
                   n_eval_episodes=5, group_size=1, progress=False)
    import ray
    ray.init(address=cluster.address)
    from gailjax.sweep import ray_engine
    nodes = ray_engine._node_of_each_list(ray, 2)
    ray.shutdown()
finally:
    cluster.shutdown()
print(json.dumps({"ran": ran, "nodes": nodes}))
"""


@pytest.mark.slow
def test_two_node_cluster_runs_the_grid(tmp_path):
    run = subprocess.run(
        [sys.executable, "-c", TWO_NODES, str(tmp_path / "store")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["ran"] == 4 and len(set(result["nodes"])) == 2  # one list on each node
    keys = [r["key"] for r in Store(tmp_path / "store").rows()]
    assert len(keys) == len(set(keys)) == 4


def test_without_ray_the_error_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(GailjaxError, match=r'pip install "gailjax\[ray\]"'):
        run_grid(_tiny_grid(), Store(tmp_path), engine="ray", progress=False)
    assert not Store(tmp_path).path.exists()
    with pytest.raises(GailjaxError, match="engine: expected one of"):
        run_grid(_tiny_grid(), Store(tmp_path), engine="dask")
    with pytest.raises(GailjaxError, match="address: only for engine 'ray'"):
        run_grid(_tiny_grid(), Store(tmp_path), address="auto")


def test_cli_address_needs_the_ray_engine(tmp_path, capsys):
    argv = ["sweep", "--preset", "smoke", "--out", str(tmp_path), "--address", "auto"]
    assert cli.main(argv) == 2
    assert "--address: only with --engine ray" in capsys.readouterr().err
