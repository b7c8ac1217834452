"""Continuous actions end to end: the expert contract (BYO and zoo), the TD3 trainer, the
tolerance fidelity with mean absolute error and R^2, BC and DAgger with regression trees, the
protocol's record and `gailjax extract --env Pendulum-v1`."""

import json

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.metrics import r2_score
from sklearn.tree import DecisionTreeRegressor

import gailjax as gj
from gailjax import cli, envs, metrics, policies, protocol, spaces, trees
from gailjax.experts import td3, zoo

PENDULUM_BOX = dict(action_low=(-2.0,), action_high=(2.0,))


def _torque(obs):
    return -3.0 * obs[1:2] - 0.5 * obs[2:3]  # unclipped: the expert clips it


def _q(obs, action):
    return -jnp.sum((action - _torque(obs)) ** 2)


# --- the expert contract --------------------------------------------------------------------------


class _Actor(nn.Module):
    @nn.compact
    def __call__(self, obs):
        return nn.Dense(1, use_bias=False)(obs)


def test_byo_continuous_experts_act_alike_and_clip_to_the_box():
    states = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32) * 3
    from_jax = policies.expert_from_function(
        _torque, obs_dim=3, critic=_q, **PENDULUM_BOX
    )
    kernel = jnp.array([[0.0], [-3.0], [-0.5]])
    from_flax = policies.expert_from_flax(
        _Actor(), {"params": {"Dense_0": {"kernel": kernel}}}, obs_dim=3, **PENDULUM_BOX
    )
    from_numpy = policies.expert_from_numpy(
        lambda b: -3.0 * b[:, 1:2] - 0.5 * b[:, 2:3],
        obs_dim=3,
        critic=lambda o, a: -np.sum((a - (-3.0 * o[:, 1:2] - 0.5 * o[:, 2:3])) ** 2, axis=1),
        **PENDULUM_BOX,
    )
    expected = np.clip(-3.0 * states[:, 1:2] - 0.5 * states[:, 2:3], -2, 2)
    assert np.abs(expected).max() == 2.0  # some actions are clipped
    for expert in (from_jax, from_flax, from_numpy):
        assert expert.kind == "continuous" and expert.action_dim == 1
        got = gj.metrics.label_states(expert, states)
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6)
    a = jnp.array([0.5])
    for expert in (from_jax, from_numpy):
        assert expert.has_critic
        np.testing.assert_allclose(
            float(expert.q_value(jnp.asarray(states[0]), a)),
            -float(np.sum((0.5 - (-3.0 * states[0, 1] - 0.5 * states[0, 2])) ** 2)),
            rtol=1e-5,
        )
    assert not from_flax.has_critic
    with pytest.raises(ValueError, match="has no critic Q"):
        from_flax.q_value(jnp.zeros(3), a)


def test_bad_continuous_experts_are_named_errors():
    with pytest.raises(ValueError, match=r"expected an action of shape \(1,\) per state"):
        policies.expert_from_function(lambda o: o[:2], obs_dim=3, **PENDULUM_BOX)
    with pytest.raises(ValueError, match="low < high"):
        policies.expert_from_function(
            _torque, obs_dim=3, action_low=(1.0,), action_high=(-1.0,)
        )
    wrong_box = policies.expert_from_function(
        _torque, obs_dim=3, action_low=(-1.0,), action_high=(1.0,)
    )
    with pytest.raises(ValueError, match="Pendulum-v1's actions are in"):
        gj.behavioural_cloning("Pendulum-v1", wrong_box)
    with pytest.raises(ValueError, match="has discrete actions, but Pendulum-v1 has continuous"):
        gj.behavioural_cloning("Pendulum-v1", gj.zoo_expert("CartPole-v1"))


# --- the tolerance fidelity, mean absolute error and R^2 ------------------------------------------


def test_action_agreement_by_hand_and_against_sklearn():
    states = np.zeros((5, 3), np.float32)
    states[:, 0] = np.arange(5)
    tree = trees.fit(states, [-2.0, -2.0, 1.0, 1.0, 1.0], max_depth=1, kind="regressor")
    policy = trees.as_policy(tree, **PENDULUM_BOX)  # acts -2, -2, 1, 1, 1
    expert_actions = np.array([[-1.7], [-1.5], [1.0], [1.45], [0.0]], np.float32)
    # range 4: tolerance 0.1 -> 0.4; errors 0.3, 0.5, 0, 0.45, 1.0
    agree = metrics.action_agreement(policy, states, expert_actions, **PENDULUM_BOX)
    assert agree.fidelity == pytest.approx(2 / 5)
    assert agree.mean_abs_error == pytest.approx((0.3 + 0.5 + 0 + 0.45 + 1.0) / 5, rel=1e-6)
    predicted = np.array([[-2.0], [-2.0], [1.0], [1.0], [1.0]])
    assert agree.r2 == pytest.approx(r2_score(expert_actions, predicted), rel=1e-5)
    wider = metrics.action_agreement(
        policy, states, expert_actions, tolerance=0.125, **PENDULUM_BOX
    )
    assert wider.fidelity == pytest.approx(4 / 5)  # 0.5 <= 4 * 0.125 now counts too
    mask = np.array([True, True, False, False, False])
    masked = metrics.action_agreement(
        policy, states[None], expert_actions[None], mask[None], **PENDULUM_BOX
    )
    assert masked.fidelity == pytest.approx(1 / 2)
    with pytest.raises(ValueError, match="tolerance: expected a fraction"):
        metrics.action_agreement(policy, states, expert_actions, tolerance=0, **PENDULUM_BOX)
    with pytest.raises(ValueError, match="expert_actions: expected shape"):
        metrics.action_agreement(policy, states, expert_actions[:, 0], **PENDULUM_BOX)


def test_two_action_dimensions_must_all_be_within_tolerance():
    states = np.zeros((2, 2), np.float32)
    policy = policies.from_function(lambda obs: jnp.array([0.0, 0.0]))
    expert_actions = np.array([[0.05, 0.05], [0.05, 0.5]], np.float32)
    agree = metrics.action_agreement(
        policy, states, expert_actions, action_low=(-1.0, -1.0), action_high=(1.0, 1.0)
    )
    assert agree.fidelity == pytest.approx(0.5)


# --- extractors and the protocol ------------------------------------------------------------------


def test_bc_fits_a_clipped_regression_tree_and_the_record_names_its_fidelity():
    # the zoo expert, 2 episodes and depth 2, as in the CLI test below: compiled once for both
    expert = gj.zoo_expert("Pendulum-v1")
    ex = gj.behavioural_cloning("Pendulum-v1", expert, depth=2, seed=1)
    assert isinstance(ex.tree, DecisionTreeRegressor) and ex.arrays.is_regressor
    assert (ex.action_low, ex.action_high) == ((-2.0,), (2.0,))
    again = gj.behavioural_cloning("Pendulum-v1", expert, depth=2, seed=1)
    for a, b in zip(jax.tree.leaves(ex.arrays), jax.tree.leaves(again.arrays), strict=True):
        np.testing.assert_array_equal(a, b)
    rec = protocol.evaluate_tree("Pendulum-v1", expert, ex, seed=1, n_episodes=2).record
    assert rec.fidelity_definition == "tolerance" and rec.fidelity_tolerance == 0.1
    d = rec.to_dict()
    assert d["fidelity_definition"] == "tolerance" and "action range" in d["fidelity_defined_as"]
    for key in ("mean_abs_error_expert_states", "r2_own_states", "fidelity_tolerance"):
        assert np.isfinite(d[key])
    # the record's test-set numbers are the checked public function's
    test_set = protocol.expert_test_set("Pendulum-v1", expert, 1, 2)
    agree = metrics.action_agreement(
        ex.policy, test_set.obs, test_set.actions, test_set.mask, **PENDULUM_BOX
    )
    assert rec.fidelity_expert_states == pytest.approx(agree.fidelity, abs=1e-6)
    assert rec.r2_expert_states == pytest.approx(agree.r2, abs=1e-5)
    strict = protocol.evaluate_tree(
        "Pendulum-v1", expert, ex, seed=1, n_episodes=2, tolerance=0.01
    ).record
    assert strict.fidelity_expert_states < rec.fidelity_expert_states
    assert strict.reward.mean == rec.reward.mean  # the same episodes, a stricter count


def test_refine_searches_a_regression_trees_thresholds_and_leaf_values():
    from gailjax import refinement
    from gailjax.errors import GailjaxError

    expert = gj.zoo_expert("Pendulum-v1")
    ex = gj.behavioural_cloning("Pendulum-v1", expert, depth=2, seed=1, ccp_alpha=0)
    # written back exactly: moved thresholds and new leaf values, compiled back bit for bit
    arrays = ex.arrays
    moved = arrays.replace(
        threshold=arrays.threshold.at[0].add(np.float32(0.3)),
        leaf_action=jnp.clip(arrays.leaf_action * np.float32(-1.5), -2.0, 2.0),
    )
    back = trees.with_parameters(ex.tree, moved)
    assert isinstance(back, DecisionTreeRegressor)
    for a, b in zip(jax.tree.leaves(trees.compile_tree(back)), jax.tree.leaves(moved), strict=True):
        np.testing.assert_array_equal(a, b)
    states = np.asarray(ex.expert_data.states)
    np.testing.assert_array_equal(
        back.predict(states).astype(np.float32).reshape(-1),
        np.asarray(trees.predict(moved, states)).reshape(-1),
    )
    small = dict(population=8, generations=3, episodes=2, selection_episodes=4)
    r = refinement.refine(
        "Pendulum-v1",
        ex,
        expert,
        seed=1,
        leaves=True,
        n_eval_episodes=2,
        n_test_episodes=2,
        **small,
    )
    assert isinstance(r.tree, DecisionTreeRegressor)
    assert r.tree.tree_.feature.tolist() == ex.tree.tree_.feature.tolist()  # the structure kept
    assert (
        r.after.fidelity_definition == "tolerance" and r.before.fidelity_definition == "tolerance"
    )
    assert r.selection_returns[r.selected] >= r.selection_returns["original"]
    assert np.all(np.abs(np.asarray(r.arrays.leaf_action)) <= 2.0)  # leaf values stay in the box
    assert r.action_high == (2.0,) and r.policy.name == "refined tree"
    classifier = trees.fit(states, (states[:, 0] > 0).astype(int), max_depth=1)
    with pytest.raises(GailjaxError, match="a DecisionTreeClassifier cannot act in Pendulum-v1 .continuous actions"):
        refinement.refine("Pendulum-v1", classifier, expert, seed=0)


def test_discrete_records_say_exact_and_carry_no_continuous_fields():
    stats = metrics.return_stats([1.0, 2.0])
    record = protocol.Evaluation(stats, stats, 0.9, 0.8, 0.1, (0.1,), 2, 10)
    d = record.to_dict()
    assert d["fidelity_definition"] == "exact" and not record.continuous
    assert d["fidelity_defined_as"] == metrics.FIDELITY_DEFINITIONS["exact"]
    assert "r2_own_states" not in d and "fidelity_tolerance" not in d


@pytest.mark.slow  # ~7 s on 2 shared cores (999-step episodes)
def test_dagger_on_continuous_actions():
    ex = gj.dagger(
        "MountainCarContinuous-v0",
        gj.controller("MountainCarContinuous-v0"),
        depth=1,
        iterations=2,
        episodes_per_iteration=2,
        selection_episodes=2,
    )
    assert ex.arrays.is_regressor and len(ex.candidates) == 2
    # the controller is bang-bang on the velocity's sign: one split on it reproduces it
    assert "car velocity" in trees.rules(
        ex.arrays, envs.make("MountainCarContinuous-v0").feature_names
    )


def test_critic_spread_by_hand_and_viper_needs_a_critic():
    from gailjax import costs

    expert = policies.expert_from_function(_torque, obs_dim=3, critic=_q, **PENDULUM_BOX)
    grid = np.asarray(costs.action_grid(expert))
    np.testing.assert_allclose(grid[:, 0], np.linspace(-2, 2, 11), atol=1e-6)
    states = jnp.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.8]])  # torque 0 and -0.4: on the grid
    # Q = -(a - torque)^2: its max over the grid is 0 (torque is a grid point), its min at the
    # far bound: -(2 - 0)^2 = -4 and -(2 + 0.4)^2 = -5.76
    np.testing.assert_allclose(costs.critic_spreads(expert, states), [4.0, 5.76], atol=1e-5)
    with pytest.raises(ValueError, match="needs the expert's critic Q"):
        gj.viper("Pendulum-v1", gj.controller("Pendulum-v1"))


@pytest.mark.slow  # ~10 s on 2 shared cores: compiles VIPER's rollouts for a new expert
def test_viper_on_continuous_actions_fits_a_weighted_regression_tree():
    expert = policies.expert_from_function(_torque, obs_dim=3, critic=_q, **PENDULUM_BOX)
    ex = gj.viper(
        "Pendulum-v1",
        expert,
        depth=2,
        iterations=2,
        episodes_per_iteration=1,
        sample_budget=200,
        selection_episodes=1,
    )
    assert ex.arrays.is_regressor and ex.action_high == (2.0,)
    assert ex.history[0]["n_unique_drawn"] < 200  # drawn by weight, with replacement


def test_discrete_only_extractors_refuse_continuous_actions_with_the_reason():
    with pytest.raises(
        ValueError, match="has continuous actions, and .*finite set.*bc, dagger, viper or gail"
    ):
        gj.aggrevate("Pendulum-v1", gj.controller("Pendulum-v1"))


# --- GAIL on continuous actions -------------------------------------------------------------------

# ccp_alpha 0: the refits' own splits (after 10 disc steps, "auto" may rightly choose a
# constant torque, which would leave nothing of the regression tree to check)
GAIL_TINY = dict(
    depth=2, epochs=1, disc_steps=10, selection_episodes=2, early_stop=False, ccp_alpha=0.0
)
GAIL_ALL_ON = dict(
    own_generator_trajectories=True,
    access_to_expert=True,
    sample_with_cost=True,
    discriminate_with_cost=True,
)


def _gail_expert():
    return policies.expert_from_function(_torque, obs_dim=3, critic=_q, **PENDULUM_BOX)


def _check_continuous_gail(ex, expert, epochs: int):
    assert isinstance(ex.tree, DecisionTreeRegressor) and ex.arrays.is_regressor
    assert (ex.action_low, ex.action_high) == ((-2.0,), (2.0,))
    assert [c.label for c in ex.candidates] == ["start"] + [f"epoch {i + 1}" for i in range(epochs)]
    assert all(h["n_kept"] > 0 for h in ex.history)
    assert ex.expert_data.actions.dtype == np.float32
    assert ex.expert_data.actions.shape == (ex.n_expert_pairs, 1)
    # every pair of tau_E is (s, E(s)): the expert episode and the DAgger steps' states
    labels = metrics.label_states(expert, ex.expert_data.states)
    np.testing.assert_allclose(ex.expert_data.actions, labels, atol=1e-6)
    # the tree acts inside the box
    actions = np.asarray(trees.predict(ex.arrays, ex.expert_data.states))
    assert np.all(np.abs(actions) <= 2.0) and len(np.unique(actions)) > 1


def test_gail_on_continuous_actions_refits_clipped_regression_trees():
    # all four options at once (own rollouts, the DAgger step, the critic's spread as the
    # cost): one compiled program; the buffer of 2 episodes keeps the discriminator's small
    expert = _gail_expert()
    ex = gj.gail("Pendulum-v1", expert, gj.GAILConfig(**GAIL_TINY, **GAIL_ALL_ON), seed=1)
    _check_continuous_gail(ex, expert, epochs=1)
    assert ex.n_expert_pairs == 200 * 2  # one expert episode, one tree episode (the DAgger step)
    # drawn by cost with replacement, then accepted by D: fewer than the 2N rows are kept
    assert 0 < ex.history[0]["n_kept"] < 2 * 200


@pytest.mark.slow  # ~40 s on 2 shared cores: compiles a group of two
def test_gail_on_continuous_actions_in_a_lockstep_group():
    from gailjax.algorithms.gail import gail_group

    expert = _gail_expert()
    tiny = {**GAIL_TINY, "epochs": 2}
    members = [(gj.GAILConfig(**tiny), 0), (gj.GAILConfig(**tiny, **GAIL_ALL_ON), 1)]
    plain, all_on = gail_group("Pendulum-v1", expert, members)
    for ex in (plain, all_on):
        _check_continuous_gail(ex, expert, epochs=2)
    assert plain.n_expert_pairs == 200 and all_on.n_expert_pairs == 200 * 3
    alone = gj.gail("Pendulum-v1", expert, members[1][0], seed=1)  # a member is the run alone
    for a, b in zip(jax.tree.leaves(alone.arrays), jax.tree.leaves(all_on.arrays), strict=True):
        np.testing.assert_array_equal(a, b)
    assert [c.reward.mean for c in alone.candidates] == [c.reward.mean for c in all_on.candidates]


def test_gail_discriminator_sees_box_scaled_actions_and_costs_need_a_critic():
    import sys

    gail_module = sys.modules["gailjax.algorithms.gail"]
    expert = _gail_expert()
    config = gj.GAILConfig(discriminate_with_cost=True)
    statics = gail_module.GroupStatics.of([config], 200)
    states = jnp.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.8], [0.0, 1.0, 0.0]])
    actions = jnp.array([[-2.0], [0.0], [1.0]])
    x = gail_module.discriminator_inputs(
        expert, states, actions, True, statics, spaces.Box((-2.0,), (2.0,))
    )
    assert x.shape == (3, gail_module.disc_input_dim(3, 1)) == (3, 5)
    np.testing.assert_array_equal(x[:, :3], states)
    np.testing.assert_allclose(x[:, 3], [-1.0, 0.0, 0.5])  # scaled to [-1, 1] by the box
    from gailjax import costs

    np.testing.assert_allclose(x[:, 4], costs.critic_spreads(expert, states))  # the critic's
    with pytest.raises(ValueError, match="needs the expert's critic Q"):
        gj.gail("Pendulum-v1", gj.controller("Pendulum-v1"), sample_with_cost=True)
    with pytest.raises(ValueError, match="cost: 'paper_text' is defined over a finite set"):
        gj.gail("Pendulum-v1", expert, discriminate_with_cost=True, cost="paper_text")


# --- TD3 and the zoo ------------------------------------------------------------------------------

TINY = td3.TD3Config(
    total_steps=256,
    n_envs=2,
    n_evals=2,
    eval_episodes=2,
    learning_starts=64,
    batch_size=16,
    updates_per_step=1,
    hidden=(8,),
)


@pytest.mark.slow  # compiling the trainer alone takes ~10 s on 2 cores
def test_td3_same_seed_same_parameters_and_a_critic():
    a = td3.train("Pendulum-v1", TINY, seed=3)
    b = td3.train("Pendulum-v1", TINY, seed=3)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.eval_returns.shape == (2,) and a.best_eval_return == a.eval_returns.max()
    assert a.expert.has_critic and a.expert.action_high == (2.0,)
    obs, action = jnp.array([1.0, 0.0, 0.0]), jnp.array([0.3])
    q1, q2 = a.critic.apply(a.params["critic"], obs, action, method=td3.TwinCritic.both)
    assert float(a.expert.q_value(obs, action)) == pytest.approx(min(float(q1), float(q2)))
    with pytest.raises(ValueError, match="TD3 trains continuous-action experts"):
        td3.train("CartPole-v1", TINY)


TARGETS = {"Pendulum-v1": -160.0, "MountainCarContinuous-v0": 90.0}


@pytest.mark.parametrize("name", envs.CONTINUOUS_ENV_NAMES)
def test_zoo_td3_experts_meet_their_targets(name):
    meta = zoo.read_metadata(zoo.zoo_path(name))
    assert meta["format"] == zoo.TD3_FORMAT and meta["training"]["algorithm"] == "TD3"
    assert meta["evaluation"]["n_episodes"] == 100 and meta["evaluation"]["mean"] >= TARGETS[name]
    config, seed = zoo.TD3_ZOO_CONFIGS[name]
    assert meta["training"]["config"] == json.loads(json.dumps(config.to_dict()))
    expert = gj.zoo_expert(name)
    assert isinstance(expert, policies.ContinuousExpert) and expert.has_critic


@pytest.mark.slow  # 100 episodes of each TD3 network: ~5 s each on 2 cores
@pytest.mark.parametrize("name", envs.CONTINUOUS_ENV_NAMES)
def test_zoo_td3_experts_repeat_their_recorded_return(name):
    meta = zoo.read_metadata(zoo.zoo_path(name))
    again = metrics.episode_returns(name, gj.zoo_expert(name), zoo.EVAL_SEED, 100)  # the same episodes
    assert again.mean == pytest.approx(meta["evaluation"]["mean"], rel=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("name", envs.CONTINUOUS_ENV_NAMES)
def test_train_expert_reproduces_the_td3_zoo_bit_for_bit(tmp_path, name):
    path = tmp_path / "expert.msgpack"
    zoo.train_and_save(name, path)
    assert path.read_bytes() == zoo.zoo_path(name).read_bytes()


# --- the command line -----------------------------------------------------------------------------


def test_extract_pendulum_prints_rules_reward_and_both_fidelities(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--env", "Pendulum-v1", "--depth", "2"]
    argv += ["--n-eval-episodes", "2"]
    assert cli.main([*argv, "--tolerance", "0.2", "--report", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "torque = " in text and "reward (tree)" in text and "reward (expert)" in text
    assert "within 0.2 x the action range" in text
    assert "fidelity, expert states" in text and "fidelity, tree's states" in text
    assert "R^2 of the actions" in text
    results = json.loads((out / "results.json").read_text())
    assert results["metrics"]["fidelity_definition"] == "tolerance"
    assert results["metrics"]["fidelity_tolerance"] == 0.2
    assert results["evaluation"]["tolerance"] == 0.2
    back = gj.job.read_tree(out)
    assert isinstance(back, DecisionTreeRegressor)
    assert trees.rules(back, results["feature_names"], results["action_names"]) == results["rules"]
    # the report: the continuous state-action map, and the definition in its metrics
    metrics_json = json.loads((out / "report" / "metrics.json").read_text())
    assert metrics_json["fidelity_tolerance"] == 0.2 and "r2_expert_states" in metrics_json
    assert (out / "report" / "state_action.png").stat().st_size > 10_000
    assert "within the tolerance" in (out / "report" / "report.md").read_text()
    assert "torque = " in (out / "report" / "rules.md").read_text()
    assert cli.main(["extract", "--tolerance", "0.2", "--out", str(tmp_path / "cp")]) == 2
    assert "CartPole-v1 has discrete actions" in capsys.readouterr().err
