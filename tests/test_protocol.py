"""The one evaluation protocol: independent key streams, no training episode in a test set,
paired comparisons, one record everywhere."""

import json
import pickle

import jax
import numpy as np
import pytest

import gailjax as gj
from gailjax import cli, host, job, metrics, protocol, rollout, trees
from gailjax.algorithms import GAILConfig, behavioural_cloning, dagger, gail, viper
from gailjax.sweep import GridRun
from gailjax.sweep.tasks import GroupTask, plan, run_task

TINY_GAIL = ["--epochs", "2", "--disc-steps", "5", "--selection-episodes", "3"]
TINY_FAMILY = [
    "--iterations", "2", "--episodes-per-iteration", "2", "--n-rollins", "8",
    "--sample-budget", "300", "--selection-episodes", "3",
]  # fmt: skip
CLI_ARGS = {
    "bc": ["--n-expert-episodes", "2"],
    "gail": [*TINY_GAIL, "--all-options"],
    "dagger": TINY_FAMILY,
    "viper": TINY_FAMILY,
    "aggrevate": TINY_FAMILY,
}


@pytest.fixture(scope="module")
def mc_expert():
    return gj.zoo_expert("MountainCar-v0")


def _rows(a) -> set[bytes]:
    a = np.ascontiguousarray(np.asarray(a, np.float32))
    return {row.tobytes() for row in a.reshape(-1, a.shape[-1])}


class StartSpy:
    """Records the start states of every episode rolled out through gailjax.rollout.rollout,
    split into what happened while ``module.name`` (the algorithms) ran and what happened after
    it returned (evaluation and test set); keeps what it returned in ``returned``."""

    def __init__(self, monkeypatch, module, name):
        self.phase = "training"
        self.starts = {"training": set(), "evaluation": set()}
        self.returned = []
        real_rollout = rollout._rollout_jit

        def spy(env, policy, key, n_episodes, **kwargs):
            traj = real_rollout(env, policy, key, n_episodes, **kwargs)
            self.starts[self.phase] |= _rows(np.asarray(traj.obs)[:, 0])
            return traj

        monkeypatch.setattr(rollout, "_rollout_jit", spy)
        run = getattr(module, name)

        def run_then_evaluate(*args, **kwargs):
            out = run(*args, **kwargs)
            self.returned.append(out)
            self.phase = "evaluation"
            return out

        monkeypatch.setattr(module, name, run_then_evaluate)

    def check_disjoint(self):
        assert self.phase == "evaluation"
        assert self.starts["training"] and self.starts["evaluation"]
        assert not self.starts["training"] & self.starts["evaluation"]


class HostStartSpy(StartSpy):
    """:class:`StartSpy` for host (gymnasium) environments: records each episode's reset seed
    and start observation, through gailjax.host.rollout."""

    def __init__(self, monkeypatch, module, name):
        super().__init__(monkeypatch, module, name)
        self.seeds = {"training": set(), "evaluation": set()}
        real_rollout = host.rollout

        def spy(env, policy, key, n_episodes):
            traj = real_rollout(env, policy, key, n_episodes)
            self.seeds[self.phase] |= set(host.reset_seeds(key, n_episodes).tolist())
            self.starts[self.phase] |= _rows(np.asarray(traj.obs)[:, 0])
            return traj

        monkeypatch.setattr(host, "rollout", spy)

    def check_disjoint(self):
        super().check_disjoint()
        assert self.seeds["training"] and self.seeds["evaluation"]
        assert not self.seeds["training"] & self.seeds["evaluation"]


# GAIL's on a host env compiles its jitted steps for host-collected pairs: slow (~30-55 s)
@pytest.mark.parametrize(
    "algo", ["bc", pytest.param("gail", marks=pytest.mark.slow), "dagger", "viper"]
)
def test_on_a_host_env_no_training_episode_is_measured_on(algo, tmp_path, monkeypatch):
    spy = HostStartSpy(monkeypatch, job, "run_algorithm")
    argv = ["extract", "--algo", algo, "--env", "gymnasium:CartPole-v1", "--depth", "2"]
    args = [*argv, *CLI_ARGS[algo], "--n-eval-episodes", "4", "--seed", "3"]
    assert cli.main([*args, "--out", str(tmp_path / algo)]) == 0
    spy.check_disjoint()
    results = json.loads((tmp_path / algo / "results.json").read_text())
    assert (
        results["env"] == "gymnasium:CartPole-v1"
        and results["metrics"]["reward"]["n_episodes"] == 4
    )


def test_streams_are_independent_of_any_split_an_algorithm_makes():
    # the hazard: with partitionable threefry fold_in(k, i) is split(k, n)[i]
    root = jax.random.key(5)
    assert np.array_equal(
        jax.random.key_data(jax.random.fold_in(root, 1)),
        jax.random.key_data(jax.random.split(root, 5)[1]),
    )
    assert len(set(protocol.TAGS.values())) == len(protocol.STREAMS)
    assert min(protocol.TAGS.values()) > 10**8  # no split of the root reaches them
    s = protocol.streams(5)
    k = protocol.algorithm_keys(5)
    every = [*s, k.expert_data, k.training]  # k.algorithm and k.selection ARE streams
    assert k.algorithm is not None and k.selection is not None
    assert np.array_equal(jax.random.key_data(k.selection), jax.random.key_data(s.selection))
    data = {np.asarray(jax.random.key_data(x)).tobytes() for x in every}
    assert len(data) == len(every)  # all distinct
    splits = _rows(jax.random.key_data(jax.random.split(root, 64)).astype(np.float32))
    assert not (
        _rows(np.stack([jax.random.key_data(x) for x in every]).astype(np.float32)) & splits
    )
    # the same seed, the same streams; another seed, others
    assert np.array_equal(
        jax.random.key_data(protocol.streams(5).test_set), jax.random.key_data(s.test_set)
    )
    assert not np.array_equal(
        jax.random.key_data(protocol.streams(6).test_set), jax.random.key_data(s.test_set)
    )
    with pytest.raises(ValueError, match="seed"):
        protocol.streams(-1)


@pytest.mark.parametrize("algo", ["bc", "gail", "dagger", "viper", "aggrevate"])
def test_cli_extract_end_to_end_and_no_training_episode_is_measured_on(
    algo, tmp_path, monkeypatch, capsys
):
    spy = StartSpy(monkeypatch, job, "run_algorithm")
    out = tmp_path / algo
    argv = ["extract", "--algo", algo, "--env", "MountainCar-v0", "--depth", "2", "--seed", "3"]
    assert cli.main([*argv, *CLI_ARGS[algo], "--n-eval-episodes", "20", "--out", str(out)]) == 0
    spy.check_disjoint()
    printed = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    config, m = results["config"], results["metrics"]
    assert results["algorithm"] == algo and results["env"] == "MountainCar-v0"
    assert config["depth"] == 2 and config["seed"] == 3
    assert results["evaluation"] == {"seed": 3, "n_episodes": 20}
    assert m["protocol"] == protocol.PROTOCOL_VERSION and m["reward"]["n_episodes"] == 20
    assert m["n_test_episodes"] == 20 and 0.0 <= m["fidelity_expert_states"] <= 1.0
    assert f"{m['reward']['mean']:.2f}" in printed and "fidelity, expert states" in printed
    assert results["versions"]["jax"] and results["versions"]["scikit-learn"]
    tree = pickle.loads((out / "tree.pkl").read_bytes())
    assert tree.max_depth == 2
    states = np.random.default_rng(0).normal(size=(500, 2)).astype(np.float32) * [0.5, 0.05]
    np.testing.assert_array_equal(tree.predict(states), trees.predict(tree, states))
    assert (out / "rules.txt").read_text().strip() == results["rules"]
    assert "if car " in printed
    if algo == "bc":
        assert config["n_expert_episodes"] == 2 and len(results["candidates"]) == 1
        return
    assert "selected tree" in printed
    if algo == "gail":
        assert config["epochs"] == 2 and config["disc_steps"] == 5
        assert config["own_generator_trajectories"] and config["access_to_expert"]
        assert config["sample_with_cost"] and config["discriminate_with_cost"]
        assert config["n_expert_episodes"] == 1  # the paper's default for GAIL
        assert results["candidates"][0]["label"] == "start"
        assert len(results["history"]) >= 1 and "disc_loss_last" in results["history"][0]
    else:
        assert config["iterations"] == 2 and len(results["candidates"]) == 2


def test_sweep_task_through_json_pairs_bc_with_gail_and_measures_no_training_episode(
    mc_expert, monkeypatch
):
    from gailjax.sweep import tasks as runner

    # GAIL's shapes are the CLI test's above (depth 2, all options, TINY_GAIL, 20 evaluation
    # episodes): its compiled programs serve this test too
    grid_runs = [
        GridRun("gail", "MountainCar-v0", 2, 1, (True, True, True, True)),
        *[GridRun("bc", "MountainCar-v0", 1, 1, replicate=r) for r in range(3)],
    ]
    spy = StartSpy(monkeypatch, runner, "extract_task")
    rows = []
    for task in plan(grid_runs, n_eval_episodes=20, epochs=2, disc_steps=5, selection_episodes=3):
        wire = json.loads(json.dumps(task.to_dict()))  # what a distributed engine would carry
        assert GroupTask.from_dict(wire) == task
        spy.phase = "training"
        runner._TEST_SETS.clear()  # made once per process: make it again under the spy
        task_rows = run_task(wire)
        spy.check_disjoint()
        assert [r["key"] for r in task_rows] == [s.key for s in task.runs]
        assert all(r["group"]["size"] == len(task.runs) for r in task_rows)
        rows += task_rows
    (g,), bcs = spy.returned[0], spy.returned[1]
    # the paper's BC baselines train on the very episode GAIL's run starts from
    for b in bcs:
        n = len(b.expert_data)
        np.testing.assert_array_equal(b.expert_data.states, g.expert_data.states[:n])
        np.testing.assert_array_equal(b.expert_data.actions, g.expert_data.actions[:n])
    assert len(g.expert_data) > n  # GAIL grew it (access to the expert)
    assert len({b.config["random_state"] for b in bcs}) == 3
    by_algo = {a: [r for r in rows if r["config"]["algorithm"] == a] for a in ("gail", "bc")}
    (gail_row,) = by_algo["gail"]
    assert {r["seed"] for r in rows} == {1000}
    # replicates: each on its own evaluation episodes
    assert len({json.dumps(r["metrics"]["reward"], sort_keys=True) for r in by_algo["bc"]}) == 3
    # the paper's H: the training trajectory's return, the same for BC and GAIL
    trained_on = gail_row["metrics"]["training_expert_reward"]
    assert all(r["metrics"]["training_expert_reward"] == trained_on for r in by_algo["bc"])
    assert trained_on == {"mean": g.expert_data_returns[0], "std": 0.0, "n_episodes": 1}
    assert gail_row["metrics"]["selection_reward"] == g.selected.reward.mean
    assert gail_row["disc_flops"] > 0 and gail_row["algorithm_config"]["disc_steps"] == 5
    assert gail_row["algorithm_config"]["n_expert_episodes"] == 1  # a default, recorded
    assert all(r["protocol"] == protocol.PROTOCOL_VERSION for r in rows)


def test_bc_and_the_dagger_family_of_one_seed_train_on_the_same_expert_episodes(mc_expert):
    bc = behavioural_cloning("MountainCar-v0", mc_expert, depth=1, n_expert_episodes=1, seed=3)
    # DAgger's and VIPER's first batch (the expert alone) is the same episode as BC's
    d = dagger("MountainCar-v0", mc_expert, depth=1, iterations=1, episodes_per_iteration=1, seed=3)
    v = viper("MountainCar-v0", mc_expert, depth=1, iterations=1, episodes_per_iteration=1, seed=3)
    n = len(bc.expert_data)
    np.testing.assert_array_equal(d.expert_data.states[:n], bc.expert_data.states)
    np.testing.assert_array_equal(v.expert_data.states[:n], bc.expert_data.states)
    np.testing.assert_array_equal(v.expert_data.actions[:n], bc.expert_data.actions)
    assert d.expert_data_returns == v.expert_data_returns == bc.expert_data_returns
    # another seed, another episode
    other = behavioural_cloning("MountainCar-v0", mc_expert, depth=1, seed=4)
    assert not np.array_equal(other.expert_data.states[0], bc.expert_data.states[0])


def test_evaluation_record_by_hand_for_a_tree_that_is_not_the_expert(mc_expert):
    tree = behavioural_cloning("MountainCar-v0", mc_expert, depth=1, seed=2)
    ev = protocol.evaluate_tree(
        "MountainCar-v0", mc_expert, tree, seed=2, n_episodes=6, n_test_episodes=4
    )
    rec = ev.record
    test_set = rollout.rollout("MountainCar-v0", mc_expert, protocol.streams(2).test_set, 4)
    mask = np.asarray(test_set.mask)
    states, actions = np.asarray(test_set.obs)[mask], np.asarray(test_set.actions)[mask]
    by_hand = float(np.mean(tree.tree.predict(states) == actions))
    assert 0.0 < by_hand < 1.0  # a depth-1 tree is not the expert
    assert rec.fidelity_expert_states == pytest.approx(by_hand, abs=1e-6)
    own = rollout.rollout("MountainCar-v0", tree.policy, protocol.evaluation_key(2), 6)
    own_mask = np.asarray(own.mask)
    own_states = np.asarray(own.obs)[own_mask]
    expert_labels = np.asarray(metrics.label_states(mc_expert, own_states))
    assert rec.fidelity_own_states == pytest.approx(
        float(np.mean(tree.tree.predict(own_states) == expert_labels)), abs=1e-6
    )
    assert rec.reward.mean == pytest.approx(float(np.asarray(own.returns).mean()))
    assert rec.n_test_episodes == 4 and rec.n_test_pairs == int(mask.sum())
    assert rec.fidelity_shifted_pairs is None
    # the same seed, the same record; the record is plain JSON with every field
    again = protocol.evaluate_tree(
        "MountainCar-v0", mc_expert, tree, seed=2, n_episodes=6, n_test_episodes=4
    )
    assert again.record.to_dict() == rec.to_dict()
    d = json.loads(json.dumps(rec.to_dict()))
    assert (
        d["protocol"] == protocol.PROTOCOL_VERSION
        and d["fidelity_expert_states"] == rec.fidelity_expert_states
    )


def test_next_state_pairing_reports_the_shifted_fidelity_beside_the_true_one(mc_expert):
    tree = behavioural_cloning("MountainCar-v0", mc_expert, depth=2, pairing="next_state")
    rec = protocol.evaluate_tree("MountainCar-v0", mc_expert, tree, n_episodes=3).record
    assert rec.pairing == "next_state"
    test_set = protocol.expert_test_set("MountainCar-v0", mc_expert, 0, 3)
    mask = np.asarray(test_set.mask)
    shifted = np.asarray(test_set.next_obs)[mask]
    actions = np.asarray(test_set.actions)[mask]
    assert rec.fidelity_shifted_pairs == pytest.approx(
        float(np.mean(tree.tree.predict(shifted) == actions)), abs=1e-6
    )
    assert rec.fidelity_expert_states == pytest.approx(
        float(np.mean(tree.tree.predict(np.asarray(test_set.obs)[mask]) == actions)), abs=1e-6
    )


def test_gail_next_state_dagger_step_labels_the_stored_state(mc_expert):
    config = GAILConfig(
        depth=2, epochs=2, disc_steps=5, selection_episodes=2, access_to_expert=True,
        pairing="next_state", early_stop=False,
    )  # fmt: skip
    ex = gail("MountainCar-v0", mc_expert, config, seed=0)
    n_initial = ex.history[0]["n_expert_pairs"]
    added = slice(n_initial, None)
    states, labels = ex.expert_data.states[added], ex.expert_data.actions[added]
    assert len(states) > 0
    # (s_{t+1}, E(s_{t+1})), as the original relabels its stored (shifted) states
    np.testing.assert_array_equal(labels, np.asarray(metrics.label_states(mc_expert, states)))


def test_evaluate_trees_checks_its_inputs(mc_expert):
    tree = behavioural_cloning("MountainCar-v0", mc_expert, depth=1)
    test_set = protocol.expert_test_set("MountainCar-v0", mc_expert, 0, 2)
    with pytest.raises(ValueError, match="one key per tree"):
        protocol.evaluate_trees(
            "MountainCar-v0", mc_expert, [tree, tree], [protocol.evaluation_key(0)], test_set
        )
    with pytest.raises(TypeError, match="DecisionTreeClassifier"):
        protocol.evaluate_trees(
            "MountainCar-v0", mc_expert, ["tree"], [protocol.evaluation_key(0)], test_set
        )
    acrobot_tree = trees.fit(np.zeros((2, 6), np.float32), [0, 1], max_depth=1)
    with pytest.raises(ValueError, match="6 features"):
        protocol.evaluate_trees(
            "MountainCar-v0", mc_expert, [acrobot_tree], [protocol.evaluation_key(0)], test_set
        )


def test_the_protocol_module_sits_below_the_algorithms():
    import ast
    import pathlib

    source = pathlib.Path(protocol.__file__).read_text()
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):  # "from gailjax import trees" counts as both
            imported |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    assert not any(
        m and m.startswith(("gailjax.algorithms", "gailjax.sweep", "gailjax.report", "gailjax.cli"))
        for m in imported
    )
    assert {"gailjax.metrics", "gailjax.rollout", "gailjax.trees"} <= imported  # it read them
