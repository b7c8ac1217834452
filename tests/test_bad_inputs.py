"""Nothing lost, nothing silent, nothing executed: one test per defect of the reliability review
(issue 19), and a fuzz test of the public API."""

import ast
import dataclasses
import io
import json
import keyword
import os
import pickle
import re
import signal
import subprocess
import sys
import time
import tokenize
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gailjax as gj
from gailjax import cli, export, policies, rollout, trees
from gailjax.errors import GailjaxError
from gailjax.sweep import Store
from gailjax.sweep.config import grid_from_file

X4 = np.random.default_rng(0).normal(size=(200, 4)).astype(np.float32)
TREE = trees.fit(X4, (X4[:, 2] + 0.5 * X4[:, 3] > 0).astype(int), max_depth=2)
POLICY = trees.as_policy(TREE)


@pytest.fixture(scope="module")
def extract_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("extract") / "run"
    argv = ["extract", "--algo", "bc", "--env", "CartPole-v1", "--depth", "1"]
    argv += ["--n-eval-episodes", "2"]
    assert cli.main([*argv, "--n-expert-episodes", "1", "--out", str(out)]) == 0
    return out


class Payload:
    """A pickle that runs code when loaded: it writes a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


# --- 1. no code runs from a shared results folder -------------------------------------------------


def test_report_never_unpickles_without_opt_in(extract_dir, tmp_path, capsys):
    shared = tmp_path / "shared"
    shared.mkdir()
    (shared / "results.json").write_bytes((extract_dir / "results.json").read_bytes())
    marker = tmp_path / "payload-ran"
    (shared / "tree.pkl").write_bytes(pickle.dumps(Payload(marker)))
    assert cli.main(["report", str(shared)]) == 2
    assert "--trust-pickle" in capsys.readouterr().err
    assert not marker.exists()
    # beside a tree.json, the pickle is never read at all, even with the opt-in
    (shared / "tree.json").write_bytes((extract_dir / "tree.json").read_bytes())
    assert cli.main(["report", str(shared), "--trust-pickle", "--n-episodes", "2"]) == 0
    assert not marker.exists()
    assert (shared / "report" / "report.html").exists()


def test_tree_json_round_trip_and_damaged_files(extract_dir, tmp_path, capsys):
    data = json.loads((extract_dir / "tree.json").read_text())
    rebuilt = trees.tree_from_json(data)
    original = pickle.loads((extract_dir / "tree.pkl").read_bytes())
    states = np.random.default_rng(1).normal(size=(2000, 4)).astype(np.float32) * 0.2
    np.testing.assert_array_equal(rebuilt.predict(states), original.predict(states))
    np.testing.assert_array_equal(trees.predict(rebuilt, states), original.predict(states))
    assert trees.rules(rebuilt) == trees.rules(original)
    for damage in (
        lambda d: d.pop("nodes"),
        lambda d: d["nodes"]["left_child"].__setitem__(0, 10**6),
        lambda d: d["nodes"]["feature"].__setitem__(0, 9),
        lambda d: d.update(format="pickle"),
        lambda d: d.update(values=[[1.0]]),
    ):
        broken = json.loads(json.dumps(data))
        damage(broken)
        with pytest.raises(GailjaxError, match="not a gailjax tree file"):
            trees.tree_from_json(broken, source="x.json")
    folder = tmp_path / "damaged"
    folder.mkdir()
    (folder / "results.json").write_bytes((extract_dir / "results.json").read_bytes())
    (folder / "tree.json").write_text((extract_dir / "tree.json").read_text()[:50])  # truncated
    assert cli.main(["report", str(folder)]) == 2
    assert "tree.json is not valid JSON" in capsys.readouterr().err
    (folder / "results.json").write_text(json.dumps({"algorithm": "bc"}))
    assert cli.main(["report", str(folder)]) == 2
    assert "has no ['env'" in capsys.readouterr().err
    (folder / "results.json").write_text("{not json")
    assert cli.main(["report", str(folder)]) == 2
    assert f"{folder / 'results.json'} is not valid JSON" in capsys.readouterr().err


# --- 2. no worker outlives its sweep --------------------------------------------------------------


def _children(pid: int) -> set[int]:
    found = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                found.add(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sweep_workers_exit_when_the_driver_is_killed(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'envs = ["MountainCar-v0"]\ndepths = [1]\nruns = [0, 1]\noptions = [[true, true, true, true]]\n'
        "bc_replicates = 0\nn_eval_episodes = 5\n[gail]\nepochs = 50\ndisc_steps = 200\n"
    )
    command = [
        sys.executable, "-m", "gailjax", "sweep", "--grid", str(grid), "--out",
        str(tmp_path / "sweep"), "--workers", "2", "--group-size", "1",
    ]  # fmt: skip
    driver = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        workers = set()
        while time.time() < deadline and len(workers) < 2:
            workers = _children(driver.pid)
            time.sleep(0.2)
        assert len(workers) >= 2, "the sweep did not start its workers"
        time.sleep(3)  # the workers are busy with their first task
        workers |= _children(driver.pid)  # and the resource tracker, if there is one
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        deadline = time.time() + 20
        while time.time() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.2)
        survivors = [p for p in workers if _alive(p)]
        assert not survivors, f"processes outlived the killed driver: {survivors}"
    finally:
        for pid in _children(driver.pid) | workers:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


# --- 3. no silent wrong results -------------------------------------------------------------------


def test_fidelity_checks_widths_and_actions():
    states = X4[:50]
    labels = np.asarray(TREE.predict(states))
    assert gj.fidelity(POLICY, states, labels) == 1.0
    with pytest.raises(GailjaxError, match="takes states of 4 features, got 3"):
        gj.fidelity(POLICY, states[:, :3], labels)
    with pytest.raises(GailjaxError, match="takes states of 4 features, got 6"):
        gj.fidelity(POLICY, np.concatenate([states, states[:, :2]], 1), labels)
    with pytest.raises(TypeError, match="integer action indices"):
        gj.fidelity(POLICY, states, labels.astype(float) + 0.4)
    with pytest.raises(GailjaxError, match=">= 0, got -1"):
        gj.fidelity(POLICY, states, np.where(labels == 0, -1, 1))
    with pytest.raises(GailjaxError, match=r"in \[0, 2\), got 7"):
        gj.fidelity(POLICY, states, np.where(labels == 0, 7, 1), n_actions=2)
    expert = gj.zoo_expert("CartPole-v1")
    with pytest.raises(GailjaxError, match=r"in \[0, 2\), got 7"):
        gj.fidelity(expert, states, np.full(50, 7))


def test_bc_checks_the_expert_fits_the_environment():
    wrong_actions = policies.expert_from_function(lambda o: o[:2], obs_dim=2, n_actions=2)
    with pytest.raises(GailjaxError, match="has 2 actions, but MountainCar-v0 has 3"):
        gj.behavioural_cloning("MountainCar-v0", wrong_actions)
    wrong_width = policies.expert_from_function(lambda o: o[:3], obs_dim=4, n_actions=3)
    with pytest.raises(GailjaxError, match="size 4, but MountainCar-v0 gives size 2"):
        gj.behavioural_cloning("MountainCar-v0", wrong_width)


def _nan_away_from_the_probe(obs):
    # finite at the probe states (|x| <= 0.05), NaN once the cart is 0.1 from the centre
    q = jnp.stack([-obs[2], obs[2]])
    return jnp.where(jnp.abs(obs[0]) > 0.1, jnp.nan, q)


def test_non_finite_expert_values_met_in_rollouts_or_labelling_raise():
    expert = policies.expert_from_function(_nan_away_from_the_probe, obs_dim=4, n_actions=2)
    with pytest.raises(GailjaxError, match="NaN or inf action values"):
        rollout.rollout("CartPole-v1", expert, 0, 4)
    with pytest.raises(GailjaxError, match="NaN or inf action values"):
        gj.behavioural_cloning("CartPole-v1", expert, depth=1)
    far = np.full((3, 4), 0.5, np.float32)
    with pytest.raises(GailjaxError, match="NaN or inf action values in 3 state"):
        gj.metrics.label_states(expert, far)


def _minus_one(obs):
    return jnp.int32(-1)


def test_a_policy_returning_minus_one_is_out_of_range_not_nan():
    # only an expert's greedy act_fn turns NaN values into the -1 marker; a user's plain
    # policy returning -1 chose an action CartPole does not have
    plain = policies.from_function(_minus_one, name="minus one")
    with pytest.raises(GailjaxError, match="^policy 'minus one' chose action -1, outside") as err:
        rollout.rollout("CartPole-v1", plain, 0, 1)
    assert "NaN" not in str(err.value)
    with pytest.raises(GailjaxError, match="action indices are >= 0, got -1"):
        gj.metrics.label_states(plain, X4[:3])
    # a plain policy's non-finite box action is named as the policy's, not an expert's values
    box = gj.Box([-2.0], [2.0])
    with pytest.raises(GailjaxError, match="^policy 'minus one' returned a NaN or inf action in 1"):
        policies.check_labels(plain, np.array([[0.5], [np.nan]]), space=box)
    expert = policies.expert_from_function(_nan_away_from_the_probe, obs_dim=4, n_actions=2)
    with pytest.raises(GailjaxError, match="NaN or inf action values in 1 state"):
        policies.check_labels(expert, np.array([0, -1, 1]))


def test_a_numpy_expert_that_raises_mid_rollout_is_named():
    calls = []

    def flaky(obs):
        calls.append(len(obs))
        if len(calls) > 3:
            raise RuntimeError("the model server went away")
        return np.stack([-obs[:, 2], obs[:, 2]], axis=1)

    expert = gj.expert_from_numpy(flaky, obs_dim=4, n_actions=2, name="flaky")
    with pytest.raises(GailjaxError, match="flaky.*the model server went away"):
        rollout.rollout("CartPole-v1", expert, 0, 2)


def test_a_flax_expert_of_the_wrong_shape_is_a_clear_error():
    class Net(nn.Module):
        @nn.compact
        def __call__(self, x):
            return nn.Dense(2)(x)

    params = Net().init(jax.random.key(0), jnp.zeros(4))
    with pytest.raises(GailjaxError, match="expert 'Net'"):
        gj.expert_from_flax(Net(), params, obs_dim=6, n_actions=2)


# --- 4. clear errors, before the work -------------------------------------------------------------


def test_output_locations_are_checked_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out in (a_file, a_file / "below"):
        assert cli.main(["extract", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--out:" in err and "extracting" not in err  # nothing was computed
    assert cli.main(["sweep", "--preset", "smoke", "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert "--out:" in err and "is not a folder" in err
    assert cli.main(["extract", "--seed", "-1", "--out", str(tmp_path / "s")]) == 2
    assert "--seed: expected an integer in [0, 2**32)" in capsys.readouterr().err


def test_main_reports_gailjax_errors_and_lets_bugs_through(monkeypatch, capsys):
    def checked(args):
        raise GailjaxError("--thing: expected this, got that")

    def bug(args):
        raise KeyError("a bug")

    monkeypatch.setattr(cli, "cmd_envs", checked)
    assert cli.main(["envs"]) == 2
    assert capsys.readouterr().err == "gailjax envs: error: --thing: expected this, got that\n"
    monkeypatch.setattr(cli, "cmd_envs", bug)
    with pytest.raises(KeyError):  # not a gailjax error: a bug, with its traceback
        cli.main(["envs"])

    def ctrl_c(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_envs", ctrl_c)  # issue 34: one line and 130, no traceback
    assert cli.main(["envs"]) == 130
    assert capsys.readouterr().err.strip() == "gailjax envs: interrupted"


# --- 5 and 6. the store: a corrupt middle line, and one sweep at a time ---------------------------


def _rows(n):
    return [{"key": f"k{i}", "protocol": 2, "i": i} for i in range(n)]


def test_a_corrupt_middle_line_is_reported_quarantined_and_recomputed(tmp_path):
    store = Store(tmp_path)
    for row in _rows(4):
        store.append(row)
    lines = store.path.read_bytes().split(b"\n")
    lines[1] = b'{"key": "k1", "trunc'  # a disk or editor accident
    lines[2] = b'["not", "a", "row"]'
    store.path.write_bytes(b"\n".join(lines))
    assert [r["key"] for r in store.rows()] == ["k0", "k3"]
    bad = store.bad_lines()
    assert len(bad) == 2 and f"{store.path}:2: not JSON" in bad[0] and ":3: not a row" in bad[1]
    assert store.finished_keys() == {"k0", "k3"}  # k1 and k2 are recomputed by the next sweep
    moved = store.repair()
    assert len(moved) == 2 and "quarantine" in moved[0]
    assert store.bad_lines() == [] and [r["key"] for r in store.rows()] == ["k0", "k3"]
    kept = (tmp_path / Store.QUARANTINE).read_bytes()
    assert b'{"key": "k1", "trunc' in kept and b'["not", "a", "row"]' in kept  # never dropped
    store.append({"key": "k1", "protocol": 2, "i": 1})
    assert [r["key"] for r in store.rows()] == ["k0", "k3", "k1"]


def test_two_sweeps_into_one_folder_the_second_is_refused(tmp_path, capsys):
    store = Store(tmp_path / "sweep")
    with store.lock():
        with pytest.raises(GailjaxError, match=f"another sweep \\(pid {os.getpid()}\\)"):
            with Store(tmp_path / "sweep").lock():
                pass
        assert cli.main(["sweep", "--preset", "smoke", "--out", str(tmp_path / "sweep")]) == 2
        assert "another sweep" in capsys.readouterr().err
    with Store(tmp_path / "sweep").lock():  # released with its holder
        pass


# --- 7 and 8. grid files checked up front, and the small ones -------------------------------------


@pytest.mark.parametrize(
    "text, message",
    [
        ('envs = "MountainCar-v0"\n', "envs in .*: expected a list, got 'MountainCar-v0'"),
        ("depths = [100]\n", "depths in .*: expected an integer <= 16, got 100"),
        ("depths = [1.5]\n", "depths in .*: expected an integer >= 1, got 1.5"),
        ('depths = "abc"\n', "depths in .*: expected a list, got 'abc'"),
        ("n_eval_episodes = 0\n", "n_eval_episodes in .*: expected an integer >= 1, got 0"),
        ("options = [[true, false]]\n", "options in .*: expected entries of 4 booleans"),
        ("runs = [-1]\n", "runs in .*: expected an integer >= 0, got -1"),
        ("[gail]\nccp_alpha = -1.0\n", "\\[gail\\] in .*: ccp_alpha: expected a finite"),
        ("[gail]\nepochs = 0\n", "\\[gail\\] in .*: epochs"),
        # issue 34: sizes that cannot be meant (a hang, 35 MB/s of memory, a late failure)
        ("n_eval_episodes = 1000000000\n", "n_eval_episodes in .*: expected an integer <= 10000"),
        ("bc_replicates = 100000000\n", "bc_replicates in .*: expected an integer <= 1000 "),
        ("runs = [5000000]\n", "runs in .*: expected an integer <= 4294966 "),
        ("[gail]\ndisc_steps = 1000000000\n", "\\[gail\\] in .*: disc_steps: 1000000000 is"),
        (
            "runs = [" + ", ".join(map(str, range(2000))) + "]\n",
            "grid: .*: 342000 runs is more than the maximum, 100000 runs in one grid; split it",
        ),
    ],
)
def test_grid_files_are_checked_before_any_work(tmp_path, text, message):
    grid = tmp_path / "grid.toml"
    grid.write_text(text)
    with pytest.raises(GailjaxError, match=message):
        grid_from_file(grid)


def test_small_ones():
    with pytest.raises(GailjaxError, match="ccp_alpha: expected a finite value >= 0, got -1"):
        gj.GAILConfig(ccp_alpha=-1)
    with pytest.raises(GailjaxError, match="seed"):
        gj.behavioural_cloning("CartPole-v1", gj.controller("CartPole-v1"), seed=-1)


# --- issue 34: sizes that cannot be meant are refused up front -----------------------------------

BILLION = 1_000_000_000


def _no_work(monkeypatch):
    """Make the work fail loudly: a check that let a size through is a failure, not a hang."""
    from gailjax import job, protocol
    from gailjax.experts import zoo

    def started(*args, **kwargs):
        raise AssertionError("the work started")

    for module, name in ((job, "extract"), (protocol, "evaluate_tree"), (zoo, "train_and_save")):
        monkeypatch.setattr(module, name, started)


def test_every_count_setting_has_a_maximum():
    from gailjax.refinement import RefineConfig
    from gailjax.settings import ALGORITHM_INFO

    configs = [a.config for a in ALGORITHM_INFO.values()] + [RefineConfig]
    counts = [
        (config.__name__, f.name, f.metadata.get("maximum"))
        for config in configs
        for f in dataclasses.fields(config)
        if f.metadata.get("check") in ("positive", "even")
    ]
    assert len(counts) >= 15
    assert [c for c in counts if not c[2]] == []  # every count field is bounded
    for config in configs:
        for f in dataclasses.fields(config):
            if f.metadata.get("maximum"):
                maximum = f.metadata["maximum"][0]
                message = f"{f.name}: {maximum + 2} is more than the maximum, {maximum}"
                with pytest.raises(GailjaxError, match=message):
                    config(**{f.name: maximum + 2})  # + 2: an even number too


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--n-eval-episodes", str(BILLION)], "--n-eval-episodes: 1000000000 is more than the "
         "maximum, 10000 episodes; use at most 10000"),
        (["--algo", "gail", "--epochs", str(BILLION)], "--epochs: 1000000000 is more than the "
         "maximum, 1000 rounds"),
        (["--algo", "gail", "--disc-steps", str(BILLION)], "--disc-steps: 1000000000 is more"),
        (["--algo", "gail", "--selection-episodes", str(BILLION)], "--selection-episodes: "),
        (["--algo", "viper", "--sample-budget", str(10**12)], "--sample-budget: "),
        (["--algo", "aggrevate", "--n-rollins", str(BILLION)], "--n-rollins: "),
        (["--algo", "bc", "--n-expert-episodes", str(BILLION)], "--n-expert-episodes: "),
    ],
)  # fmt: skip
def test_cli_sizes_that_cannot_be_meant_are_refused_before_any_work(
    argv, message, tmp_path, capsys, monkeypatch
):
    _no_work(monkeypatch)
    assert cli.main(["extract", *argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and "extracting" not in err and len(err.splitlines()) == 1


def test_train_expert_total_steps_are_bounded(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    argv = ["train-expert", "--total-steps", str(10**12), "--out", str(tmp_path / "e.msgpack")]
    assert cli.main(argv) == 2
    assert "--total-steps: 1000000000000 is more than the maximum" in capsys.readouterr().err


def test_report_refuses_a_results_json_asking_for_a_billion_episodes(
    extract_dir, tmp_path, capsys, monkeypatch
):
    shared = tmp_path / "shared"
    shared.mkdir()
    results = json.loads((extract_dir / "results.json").read_text())
    results["evaluation"]["n_episodes"] = BILLION
    (shared / "results.json").write_text(json.dumps(results))
    (shared / "tree.json").write_bytes((extract_dir / "tree.json").read_bytes())
    _no_work(monkeypatch)
    assert cli.main(["report", str(shared)]) == 2
    err = capsys.readouterr().err
    assert "evaluation.n_episodes in" in err and "1000000000 is more than the maximum" in err
    assert cli.main(["report", str(shared), "--n-episodes", str(BILLION)]) == 2
    assert "--n-episodes: 1000000000 is more than the maximum" in capsys.readouterr().err


def test_python_api_sizes_are_refused_where_they_are_given():
    from gailjax import protocol
    from gailjax.refinement import RefineConfig
    from gailjax.sweep import paper_grid
    from gailjax.sweep.tasks import plan

    with pytest.raises(GailjaxError, match="epochs: 1000000000 is more than the maximum, 1000"):
        gj.GAILConfig(epochs=BILLION)
    with pytest.raises(GailjaxError, match="n_eval_episodes: 1000000000 is more than"):
        gj.extract("CartPole-v1", "controller", n_eval_episodes=BILLION)
    with pytest.raises(GailjaxError, match="n_test_episodes: 1000000000 is more than"):
        protocol.expert_test_set("CartPole-v1", gj.controller("CartPole-v1"), 0, BILLION)
    # one batched rollout per generation: population x episodes episodes at once
    with pytest.raises(GailjaxError, match="episodes: 1000 for each of 33 trees is 33000"):
        RefineConfig(episodes=1000)
    with pytest.raises(GailjaxError, match="n_eval_episodes: 1000000000 is more than"):
        plan(paper_grid(envs=("MountainCar-v0",)), n_eval_episodes=BILLION)
    with pytest.raises(GailjaxError, match=r"bc_replicates: expected an integer in \[0, 1000\]"):
        paper_grid(bc_replicates=10**8)
    with pytest.raises(GailjaxError, match=r"run: expected an integer in \[0, 4294966\]"):
        paper_grid(runs=(5_000_000,))
    with pytest.raises(GailjaxError, match="300000 runs is more than the maximum, 100000"):
        paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=range(10_000), bc_replicates=11)


# --- issue 34, 9: the command line's one-line errors, before the work ----------------------------


@pytest.mark.parametrize("seed", [str(2**63), "-5", str(2**32)])
def test_train_expert_checks_its_seed_as_extract_does(seed, tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    argv = ["train-expert", "--seed", seed, "--out", str(tmp_path / "e.msgpack")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"--seed: expected an integer in [0, 2**32), got {seed}" in err
    assert not (tmp_path / "e.msgpack").exists()


def test_output_paths_are_checked_before_the_work(tmp_path, capsys, monkeypatch):
    _no_work(monkeypatch)
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    (tmp_path / "folder.msgpack").mkdir()
    long = "x" * 300
    cases = [
        (["train-expert", "--out", str(a_file / "x.msgpack")], f"--out: {a_file} exists and is "
         "not a folder"),
        (["train-expert", "--out", str(tmp_path / "folder.msgpack")], "is a folder; give the name"),
        (["train-expert", "--out", str(tmp_path / f"{long}.msgpack")], "bytes, longer than this "
         "file system allows"),
        (["extract", "--out", str(tmp_path / long)], "--out: cannot write into"),
        (["sweep", "--preset", "smoke", "--out", str(tmp_path / long)], "--out: cannot write"),
    ]  # fmt: skip
    for argv, message in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.splitlines()) == 1, (argv, err)
        assert err.startswith(f"gailjax {argv[0]}: error: --out: ")
    for argv in (["tables", str(tmp_path / long)], ["report", str(tmp_path / long)]):
        assert cli.main(argv) == 2, argv  # a folder to read: no file system takes its name
        err = capsys.readouterr().err
        assert "File name too long; choose a shorter name" in err and len(err.splitlines()) == 1


# --- the fuzz test: a correct result or gailjax's own error, never an internal one ----------------

FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
SPECIAL = st.sampled_from([0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e30, -1e-30])


@st.composite
def arrays(draw, max_rows=6):
    rows = draw(st.integers(0, max_rows))
    cols = draw(st.sampled_from([0, 1, 3, 4, 5]))
    dtype = draw(st.sampled_from([np.float32, np.float64, np.int64, np.bool_, object]))
    ndim = draw(st.sampled_from([1, 2, 3]))
    values = np.asarray(
        draw(
            st.lists(
                st.one_of(st.floats(-3, 3), SPECIAL), min_size=rows * cols, max_size=rows * cols
            )
        ),
        dtype=np.float64,
    ).reshape(rows, cols)
    if ndim == 1:
        values = values.reshape(-1)
    elif ndim == 3:
        values = values[None]
    if dtype is object:
        return values.astype(object)
    with np.errstate(invalid="ignore", over="ignore"):
        return values.astype(dtype)


@FUZZ
@given(states=arrays())
def test_fuzz_predict(states):
    try:
        out = trees.predict(TREE, states)
    except GailjaxError:
        return
    x = np.asarray(states, np.float32).reshape(-1, 4)
    big = np.finfo(np.float32).max  # scikit-learn refuses inf; past every threshold alike
    expected = TREE.predict(np.clip(x, -big, big)) if len(x) else np.zeros(0)
    np.testing.assert_array_equal(np.asarray(out).reshape(-1), expected)


@FUZZ
@given(states=arrays(), actions=arrays(max_rows=6))
def test_fuzz_fidelity(states, actions):
    try:
        value = gj.fidelity(POLICY, states, np.asarray(actions).reshape(-1)[: len(states)])
    except GailjaxError:
        return
    x = np.asarray(states, np.float32)
    a = np.asarray(actions).reshape(-1)[: len(states)]
    big = np.finfo(np.float32).max
    assert value == pytest.approx(
        float(np.mean(TREE.predict(np.clip(x, -big, big)) == a)), abs=1e-6
    )


@FUZZ
@given(obs_dim=st.integers(-1, 5), n_actions=st.integers(-1, 4), out_dim=st.integers(0, 4),
       poison=SPECIAL, kind=st.sampled_from(["function", "numpy"]))  # fmt: skip
def test_fuzz_expert_adapters(obs_dim, n_actions, out_dim, poison, kind):
    def values(obs):
        return jnp.full((out_dim,), poison) + obs.sum()

    def values_np(obs):
        return np.full((obs.shape[0], out_dim), poison) + obs.sum(1, keepdims=True)

    try:
        if kind == "function":
            expert = gj.expert_from_function(values, obs_dim=obs_dim, n_actions=n_actions)
        else:
            expert = gj.expert_from_numpy(values_np, obs_dim=obs_dim, n_actions=n_actions)
    except GailjaxError:
        return
    # built: then it is well formed, finite on the probe, and labels states with valid actions
    assert expert.obs_dim == obs_dim and expert.n_actions == n_actions == out_dim
    labels = np.asarray(gj.metrics.label_states(expert, np.zeros((3, obs_dim), np.float32)))
    assert ((labels >= 0) & (labels < n_actions)).all()


@FUZZ
@given(
    rows=st.integers(1, 5), poison=SPECIAL, pairing=st.sampled_from(["state", "next_state", "x"])
)
def test_fuzz_to_dataset(rows, poison, pairing):
    traj = rollout.rollout("CartPole-v1", gj.controller("CartPole-v1"), 0, 1)
    obs = np.asarray(traj.obs).copy()
    obs[0, :rows, 0] = poison
    try:
        data = rollout.to_dataset(traj._replace(obs=obs), pairing=pairing)
    except GailjaxError:
        return
    assert pairing in ("state", "next_state") and len(data) == traj.n_steps
    source = obs if pairing == "state" else np.asarray(traj._replace(obs=obs).next_obs)
    np.testing.assert_array_equal(data.states, source[np.asarray(traj.mask)])


# the export writers: any names, any function name; the code is the writer's own or refused

EXPORT_ARRAYS = trees.compile_tree(TREE)
C_KEYWORDS_SEEN = {"auto", "char", "const", "float", "if", "int", "return", "void", "while"}
NAME_PIECES = st.sampled_from(
    ['"""', "'''", '"', "'", "\\", "\\N{", "*/", "/*", "//", "??/", "?", "*", "#", "#include x"]
    + ["\n", "\r", "\x00", "\x0c", "\x1b", "\x85", "\u2028", "\u202e", "\ufeff", "\ud800", " "]
    + ["import os", "int f(void) { return 1; }", ";", "{", "}", "θ", "𝔽"]
)
HOSTILE_NAMES = st.lists(st.one_of(st.text(max_size=6), NAME_PIECES), max_size=6).map("".join)
FUNCTION_NAMES = st.one_of(
    st.sampled_from(sorted(C_KEYWORDS_SEEN) + ["class", "None", "True", "def", "lambda"])
    | st.sampled_from(["len", "float", "ValueError", "FEATURE_NAMES", "__doc__", "__name__"])
    | st.sampled_from(["__LINE__", "_Bool", "main", "new", "match", "obs", "x0", "_", "print"]),
    st.from_regex(r"\A[A-Za-z_][A-Za-z0-9_]{0,6}\Z"),
    st.text(max_size=4),
)


def _refused_name(err: GailjaxError, name: str) -> bool:
    """A refusal says --name; an accepted name is an ASCII identifier."""
    assert str(err).startswith(f"--name: {name!r} is "), err
    return not (name.isidentifier() and name.isascii())


@FUZZ
@given(
    env=HOSTILE_NAMES,
    features=st.lists(HOSTILE_NAMES, min_size=4, max_size=4),
    actions=st.lists(HOSTILE_NAMES, min_size=2, max_size=3),
    name=FUNCTION_NAMES,
)
def test_fuzz_export_writers(env, features, actions, name):
    names = dict(env_name=env, function_name=name)
    try:
        source = export.to_python(EXPORT_ARRAYS, features, actions, **names)
    except GailjaxError as err:
        invalid = _refused_name(err, name)
        dunder = name.startswith("__") and name.endswith("__")
        used = {"len", "float", "ValueError", "FEATURE_NAMES", "ACTION_NAMES"}
        assert invalid or keyword.iskeyword(name) or dunder or name in used, name
    else:
        # as a file: UTF-8, a docstring, two tuples of the names as data, and the function
        module = ast.parse(source.encode("utf-8"))
        assert [type(node).__name__ for node in module.body] == [
            "Expr",
            "Assign",
            "Assign",
            "FunctionDef",
        ]
        plain = ast.parse(export.to_python(EXPORT_ARRAYS, function_name=name))
        assert ast.dump(module.body[3]) == ast.dump(plain.body[3])  # comments aside, the same
        namespace: dict = {}
        exec(compile(source.encode("utf-8"), "policy.py", "exec"), namespace)
        assert set(namespace) == {"__builtins__", "__doc__", "FEATURE_NAMES", "ACTION_NAMES", name}
        assert namespace["FEATURE_NAMES"] == tuple(features)
        assert namespace["ACTION_NAMES"] == tuple(actions)
        policy = namespace[name]
        assert [policy(list(map(float, s))) for s in X4[:20]] == list(TREE.predict(X4[:20]))
        lines = io.StringIO(source).readline
        comments = [t.string for t in tokenize.generate_tokens(lines) if t.type == tokenize.COMMENT]
        for text in [namespace["__doc__"], *comments]:
            assert all(ch.isprintable() for ch in text.replace("\n", "")), repr(text)
            assert '"' not in text and "\\" not in text, repr(text)
    try:
        c_source = export.to_c(EXPORT_ARRAYS, features, actions, **names)
    except GailjaxError as err:
        invalid = _refused_name(err, name)
        reserved = name.startswith("__") or name[:1] == "_" and name[1:2].isupper()
        keywords = export._C_KEYWORDS | export._CPP_KEYWORDS
        assert invalid or reserved or name == "main" or name in keywords, name
    else:
        assert name not in C_KEYWORDS_SEEN | {"class", "new", "main", "__LINE__", "_Bool"}
        # no splice, no trigraph, no string literal: the compiler's comments are these
        assert c_source.isascii() and "\\" not in c_source and "??" not in c_source
        plain_c = export.to_c(EXPORT_ARRAYS, function_name=name)

        def code(text):
            return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)

        assert code(c_source) == code(plain_c)  # outside its comments, the file is the writer's


# --- issue 34 item 7: a tree read back acts in its environment's actions --------------------------

LABELS_WITH = {
    "[-1, 1]": np.where(X4[:, 2] > 0, 1, -1),
    "[0, 7]": np.where(X4[:, 2] > 0, 7, 0),
}


def _relabel(data: dict, classes: list[int]) -> None:
    """A tree file's classes renamed, in its nodes and in its compiled leaf actions alike (the
    reader refuses arrays that are not its nodes' compiled form)."""
    old = np.asarray(data["classes"])
    leaf = np.asarray(data["arrays"]["leaf_action"])
    data["arrays"]["leaf_action"] = np.asarray(classes)[np.searchsorted(old, leaf)].tolist()
    data["classes"] = classes


@pytest.mark.parametrize("classes", sorted(LABELS_WITH))
def test_report_refuses_a_tree_whose_classes_are_not_the_envs_actions(
    extract_dir, tmp_path, capsys, monkeypatch, classes
):
    """`gailjax report` scored a tree.json of classes [-1, 1], its -1 leaf "push right"."""
    _no_work(monkeypatch)
    shared = tmp_path / "shared"
    shared.mkdir()
    (shared / "results.json").write_bytes((extract_dir / "results.json").read_bytes())
    data = json.loads((extract_dir / "tree.json").read_text())
    _relabel(data, json.loads(classes))
    (shared / "tree.json").write_text(json.dumps(data))
    assert cli.main(["report", str(shared)]) == 2
    err = capsys.readouterr().err
    assert f"{shared / 'tree.json'}: classes {classes} are not all actions of CartPole-v1" in err
    assert len(err.strip().splitlines()) == 1
    # a pickle, read with --trust-pickle, is checked the same
    (shared / "tree.json").unlink()
    fitted = trees.fit(X4, LABELS_WITH[classes], max_depth=2)
    (shared / "tree.pkl").write_bytes(pickle.dumps(fitted))
    assert cli.main(["report", str(shared), "--trust-pickle"]) == 2
    assert f"{shared / 'tree.pkl'}: classes {classes} are not all" in capsys.readouterr().err


def test_api_readers_refuse_a_tree_whose_classes_are_not_the_envs_actions(monkeypatch, tmp_path):
    """gj.evaluate_tree and gj.refine evaluated and refined a tree of classes [0, 7]; the
    report writer labelled its leaves; each refuses it before any work."""
    from gailjax import protocol, refinement
    from gailjax.report import write_report_for_tree

    def started(*args, **kwargs):
        raise AssertionError("the work started")

    monkeypatch.setattr(protocol, "expert_test_set", started)
    monkeypatch.setattr(refinement, "_search_space", started)
    expert = gj.controller("CartPole-v1")
    for labels in LABELS_WITH.values():
        fitted = trees.fit(X4, labels, max_depth=2)
        with pytest.raises(GailjaxError, match="classes .* not all actions of CartPole-v1"):
            gj.evaluate_tree("CartPole-v1", expert, fitted, n_episodes=2)
        with pytest.raises(GailjaxError, match="classes .* not all actions of CartPole-v1"):
            gj.refine("CartPole-v1", fitted, expert, seed=0)
        evaluated = protocol.EvaluationWithEpisodes(None, None, None, None)
        with pytest.raises(GailjaxError, match="classes .* not all actions of CartPole-v1"):
            write_report_for_tree(fitted, "CartPole-v1", expert, {}, tmp_path, evaluated)
    # a regression tree's values: one per action dimension, finite
    pendulum = gj.make("Pendulum-v1")
    two_outputs = trees.DecisionTreeRegressor(max_depth=2).fit(X4[:, :3], X4[:, :2])
    with pytest.raises(GailjaxError, match="2 outputs .* Pendulum-v1 has 1 action dimension"):
        pendulum.action_space.check_tree(two_outputs, pendulum.name)
    one = trees.DecisionTreeRegressor(max_depth=2).fit(X4[:, :3], X4[:, 0])
    one.tree_.value[0, 0, 0] = np.nan
    with pytest.raises(GailjaxError, match="finite node values"):
        pendulum.action_space.check_tree(one, pendulum.name, source="tree.pkl")
    arrays = trees.compile_tree(trees.DecisionTreeRegressor(max_depth=1).fit(X4[:, :3], X4[:, 0]))
    pendulum.action_space.check_tree_arrays(arrays, pendulum.name)
    with pytest.raises(GailjaxError, match="leaf values must be finite"):
        pendulum.action_space.check_tree_arrays(
            arrays.replace(leaf_action=arrays.leaf_action * np.nan), pendulum.name
        )


# --- issue 34 item 9: a damaged tree file is one line naming it, never a traceback ---------------

DEEP_TREE = trees.fit(X4, (X4[:, 0] > 0).astype(int) + (X4[:, 1] > 0.5), max_depth=3)


def _two_parents(d):
    d["nodes"]["right_child"][0] = d["nodes"]["left_child"][0]


TREE_DAMAGE = {
    "nodes as a list": lambda d: d.update(nodes=[1, 2, 3]),
    "a node field as an int": lambda d: d["nodes"].update(feature=3),
    "thresholds as strings": lambda d: d["nodes"].update(
        threshold=[str(t) for t in d["nodes"]["threshold"]]
    ),
    "a threshold as a word": lambda d: d["nodes"]["threshold"].__setitem__(0, "abc"),
    "a child index as a float": lambda d: d["nodes"]["left_child"].__setitem__(0, 1.5),
    "max_depth smaller than the tree": lambda d: d.update(max_depth=d["max_depth"] - 1),
    "params.max_depth smaller than the tree": lambda d: d["params"].update(max_depth=1),
    "classes as floats": lambda d: d.update(classes=[0.5, 1.5, 2.5]),
    "classes as strings": lambda d: d.update(classes=["0", "1", "2"]),
    "n_features as a string": lambda d: d.update(n_features="4"),
    "params as a list": lambda d: d.update(params=[["max_depth", 3]]),
    "a node with two parents": _two_parents,
}


@pytest.mark.parametrize("damage", sorted(TREE_DAMAGE))
def test_a_damaged_tree_json_is_a_one_line_error_naming_it(tmp_path, capsys, damage):
    """`nodes` as a list, a node field as an int, thresholds as strings and `max_depth`
    smaller than the tree gave tracebacks (or, for "0.5" strings, a tree read anyway)."""
    data = json.loads(json.dumps(trees.tree_to_json(DEEP_TREE)))
    assert data["max_depth"] == 3
    TREE_DAMAGE[damage](data)
    with pytest.raises(GailjaxError, match="^x.json: not a gailjax tree file"):
        trees.tree_from_json(data, source="x.json")
    folder = tmp_path / "shared"
    folder.mkdir()
    (folder / "tree.json").write_text(json.dumps(data))
    assert cli.main(["export", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'tree.json'}: not a gailjax tree file" in err
    assert len(err.strip().splitlines()) == 1
    assert not (folder / "policy.py").exists()


def test_json_nested_200k_deep_is_a_one_line_error(tmp_path, capsys):
    """A tree.json (or results.json) nested 200k deep was a RecursionError traceback."""
    folder = tmp_path / "shared"
    folder.mkdir()
    (folder / "tree.json").write_text("[" * 200_000 + "]" * 200_000)
    assert cli.main(["export", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'tree.json'} is nested too deeply to read" in err
    assert len(err.strip().splitlines()) == 1
    (folder / "tree.json").write_text(json.dumps(trees.tree_to_json(DEEP_TREE)))
    (folder / "results.json").write_text('{"env": ' + "[" * 200_000 + "]" * 200_000 + "}")
    assert cli.main(["export", str(folder)]) == 2
    assert f"{folder / 'results.json'} is nested too deeply" in capsys.readouterr().err
    with pytest.raises(GailjaxError, match="results.json is nested too deeply"):
        gj.to_gymnasium_policy(folder)


EXPORT_DAMAGE = {
    "thresholds as strings": lambda d: d.update(
        threshold=[None if t is None else str(t) for t in d["threshold"]]
    ),
    "features as strings": lambda d: d.update(feature=[str(f) for f in d["feature"]]),
    "is_split as ints": lambda d: d.update(is_split=[int(s) for s in d["is_split"]]),
    "leaf actions as floats": lambda d: d.update(leaf_action=[a + 0.5 for a in d["leaf_action"]]),
    "max_depth as a string": lambda d: d.update(max_depth="3"),
    "max_depth smaller than the arrays": lambda d: d.update(max_depth=2),
}
OLD_EXPORT = Path(__file__).parent / "data" / "trees" / "export_v1.json"  # gailjax.tree-arrays/1


@pytest.mark.parametrize("damage", sorted(EXPORT_DAMAGE))
@pytest.mark.parametrize("where", ["arrays", "old export", "arrays alone"])
def test_a_damaged_export_json_is_refused(damage, where):
    """The arrays of a tree file (with its estimator, alone, or an old export's) are checked."""
    if where == "old export":
        data = json.loads(OLD_EXPORT.read_text())
        arrays = data
    else:
        tree = DEEP_TREE if where == "arrays" else trees.compile_tree(DEEP_TREE)
        data = json.loads(json.dumps(export.to_json(tree)))
        arrays = data["arrays"]
    EXPORT_DAMAGE[damage](arrays)
    with pytest.raises(GailjaxError, match="^p.json: not a gailjax tree file"):
        export.tree_arrays_from_json(data, "p.json")
