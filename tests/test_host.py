"""The host backend: gymnasium environments stepped on the host give the same Trajectories, from
reset seeds drawn from the key, and the algorithms that do not restore states run on them."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gailjax as gj
from gailjax import algorithms, envs, host, metrics, protocol, rollout, trees

HOST_CARTPOLE = "gymnasium:CartPole-v1"


@pytest.fixture(scope="module")
def cartpole_expert():
    return gj.zoo_expert("CartPole-v1")


def test_a_prefixed_jax_name_is_stepped_on_the_host_and_a_plain_one_stays_jax():
    spec = envs.make(HOST_CARTPOLE)
    assert spec.backend == "host" and spec.on_host and spec.name == HOST_CARTPOLE
    assert spec.feature_names == envs.make("CartPole-v1").feature_names  # the names table
    assert spec.max_steps == 500 and spec.n_actions == 2
    assert envs.make("CartPole-v1").backend == "jax"
    assert envs.make(HOST_CARTPOLE).env is spec.env  # one HostEnv per id
    assert envs.make(spec.name).env is spec.env  # the name round-trips (results.json)


def test_host_rollout_of_the_zoo_expert_matches_the_jax_one(cartpole_expert):
    on_host = rollout.rollout(HOST_CARTPOLE, cartpole_expert, 0, 6)
    in_jax = rollout.rollout("CartPole-v1", cartpole_expert, 0, 6)
    assert np.asarray(in_jax.returns).min() == 500.0  # the zoo expert balances the pole
    np.testing.assert_array_equal(np.asarray(on_host.returns), np.asarray(in_jax.returns))
    for field in ("obs", "actions", "rewards", "terminated", "mask", "final_obs", "lengths"):
        a, b = getattr(on_host, field), getattr(in_jax, field)
        assert a.shape == b.shape and a.dtype == b.dtype, field
    assert on_host.env_states is None


def test_a_trees_host_trajectories_are_the_jax_rollouts_shapes_and_frozen_after_the_end():
    states = np.array([[0, 0, -1, 0], [0, 0, 1, 0]], np.float32)
    tree = trees.fit(states, np.array([1, 0]), max_depth=1)
    policy = trees.as_policy(tree)  # pushes the way the pole falls: short episodes
    on_host = rollout.rollout(HOST_CARTPOLE, policy, 3, 4)
    in_jax = rollout.rollout("CartPole-v1", policy, 3, 4)
    for a, b in zip(on_host[:8], in_jax[:8], strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
    lengths, mask = np.asarray(on_host.lengths), np.asarray(on_host.mask)
    assert (lengths < 20).all() and (mask.sum(axis=1) == lengths).all()
    obs, rewards = np.asarray(on_host.obs), np.asarray(on_host.rewards)
    for e, n in enumerate(lengths):
        assert rewards[e, n:].sum() == 0 and np.asarray(on_host.terminated)[e, n - 1]
        np.testing.assert_array_equal(obs[e, n:], np.broadcast_to(obs[e, n], obs[e, n:].shape))
        np.testing.assert_array_equal(np.asarray(on_host.final_obs)[e], obs[e, n])
    np.testing.assert_array_equal(np.asarray(on_host.next_obs)[:, 0], obs[:, 1])


def test_each_episode_starts_from_its_reset_seed_drawn_from_the_key(cartpole_expert):
    key = jax.random.key(11)
    seeds = host.reset_seeds(key, 5)
    assert len(set(seeds.tolist())) == 5
    traj = rollout.rollout(HOST_CARTPOLE, cartpole_expert, key, 5)
    reference = gymnasium.make("CartPole-v1")
    for e, seed in enumerate(seeds):
        np.testing.assert_array_equal(
            np.asarray(traj.obs)[e, 0], reference.reset(seed=int(seed))[0]
        )
    again = rollout.rollout(HOST_CARTPOLE, cartpole_expert, key, 5)  # same key, same episodes
    for a, b in zip(traj[:8], again[:8], strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    other = rollout.rollout(HOST_CARTPOLE, cartpole_expert, jax.random.key(12), 5)
    assert not np.array_equal(np.asarray(other.obs)[:, 0], np.asarray(traj.obs)[:, 0])


def test_the_same_seed_gives_the_same_tree_on_a_host_env(cartpole_expert):
    kw = dict(depth=2, n_expert_episodes=2, seed=4)
    a = algorithms.behavioural_cloning(HOST_CARTPOLE, cartpole_expert, **kw)
    b = algorithms.behavioural_cloning(HOST_CARTPOLE, cartpole_expert, **kw)
    np.testing.assert_array_equal(a.tree.tree_.threshold, b.tree.tree_.threshold)
    assert a.env_name == HOST_CARTPOLE and a.n_expert_pairs == 1000


def test_the_protocol_measures_a_trees_own_host_episodes(cartpole_expert):
    # BC, DAgger and VIPER through the CLI on a host env: tests/test_protocol.py
    ex = algorithms.behavioural_cloning(
        HOST_CARTPOLE, cartpole_expert, depth=2, n_expert_episodes=1
    )
    ev = protocol.evaluate_tree(
        HOST_CARTPOLE, cartpole_expert, ex, seed=1, n_episodes=3, n_test_episodes=2
    )
    rec = ev.record
    assert rec.reward.n_episodes == 3 and rec.expert_reward.mean == 500.0
    assert 0.5 < rec.fidelity_expert_states <= 1.0 and 0.0 <= rec.fidelity_own_states <= 1.0
    assert ev.tree_episodes.obs.shape == (3, 500, 4) and rec.n_test_episodes == 2
    # the measured episodes are the tree's own host episodes of the evaluation key
    again = rollout.rollout(HOST_CARTPOLE, ex.policy, protocol.evaluation_key(1), 3)
    np.testing.assert_array_equal(np.asarray(ev.tree_episodes.obs), np.asarray(again.obs))
    labels = np.asarray(metrics.label_states(cartpole_expert, again.obs))
    mask = np.asarray(again.mask)
    own = np.mean((labels == np.asarray(again.actions))[mask])
    assert rec.fidelity_own_states == pytest.approx(own, abs=1e-6)


def test_aggrevate_refuses_a_host_env_with_the_reason(cartpole_expert):
    reason = "AggreVaTe branches rollouts from visited states, which needs to copy and restore"
    with pytest.raises(
        ValueError, match=f"aggrevate: gymnasium:CartPole-v1 is a gymnasium .*{reason}"
    ):
        algorithms.aggrevate(HOST_CARTPOLE, cartpole_expert)


@pytest.mark.slow  # two GAIL runs on the host: ~40 s on 2 shared cores
def test_gail_on_a_host_env_is_deterministic_and_grows_its_expert_data(cartpole_expert):
    kw = dict(seed=2, epochs=2, disc_steps=3, selection_episodes=2, depth=2, early_stop=False)
    kw["access_to_expert"] = True
    a = algorithms.gail(HOST_CARTPOLE, cartpole_expert, **kw)
    b = algorithms.gail(HOST_CARTPOLE, cartpole_expert, **kw)
    np.testing.assert_array_equal(a.tree.tree_.threshold, b.tree.tree_.threshold)
    assert [h["n_kept"] for h in a.history] == [h["n_kept"] for h in b.history]
    # access_to_expert: each epoch's host episodes of the tree, labelled, join tau_E
    assert a.history[1]["n_expert_pairs"] > a.history[0]["n_expert_pairs"] == 500


def test_what_cannot_step_a_host_env_says_so(cartpole_expert):
    spec = envs.make(HOST_CARTPOLE)
    with pytest.raises(ValueError, match="rollout_batch .* cannot step; use gailjax.rollout"):
        rollout.rollout_batch(spec, cartpole_expert, jax.random.key(0), 2)
    with pytest.raises(ValueError, match="record_states: .* cannot copy or restore"):
        rollout.rollout(spec, cartpole_expert, 0, 2, record_states=True)
    from gailjax.sweep.grid import check_sweep_env

    with pytest.raises(ValueError, match="envs: gymnasium:CartPole-v1 is a gymnasium .* sweep"):
        check_sweep_env(HOST_CARTPOLE, "envs")


class _NoLimit(gymnasium.Env):
    """A user's environment: a point that drifts by its action, no time limit of its own."""

    observation_space = gymnasium.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gymnasium.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self.x.copy(), {}

    def step(self, action):
        self.x = self.x + (0.1 if action == 1 else -0.1)
        return self.x.copy(), float(self.x[0]), bool(abs(self.x[0]) > 2), False, {}


def test_a_users_gymnasium_env_instance_with_its_names():
    with pytest.raises(ValueError, match="env: _NoLimit has no step limit; pass max_steps=N"):
        gj.make(_NoLimit())
    spec = gj.make(_NoLimit(), feature_names=["x", "y"], action_names=["down", "up"], max_steps=7)
    assert spec.on_host and spec.feature_names == ("x", "y") and spec.action_names == ("down", "up")
    policy = gj.policies.from_function(lambda o: jnp.int32(1))
    traj = rollout.rollout(spec, policy, 0, 3)
    assert traj.obs.shape == (3, 7, 2) and np.asarray(traj.lengths).max() <= 7
    np.testing.assert_allclose(
        np.asarray(traj.obs)[:, 1] - np.asarray(traj.obs)[:, 0], 0.1, atol=1e-6
    )


class _DictEnv(_NoLimit):
    observation_space = gymnasium.spaces.Dict({"x": _NoLimit.observation_space})


class _MultiDiscreteEnv(_NoLimit):
    action_space = gymnasium.spaces.MultiDiscrete([2, 2])


def test_bad_host_envs_are_refused_in_one_line_before_any_work():
    with pytest.raises(ValueError, match="env: unknown environment 'Nope-v0'"):
        gj.make("Nope-v0")
    with pytest.raises(ValueError, match="env: gymnasium has no environment 'Nope-v0'; register"):
        gj.make("gymnasium:Nope-v0")
    with pytest.raises(
        ValueError, match="params: gymnasium:CartPole-v1 is a gymnasium environment"
    ):
        gj.make(HOST_CARTPOLE, params=envs.make("CartPole-v1").params)
    with pytest.raises(ValueError, match="max_steps: CartPole-v1 is a gymnax environment"):
        gj.make("CartPole-v1", max_steps=10)
    with pytest.raises(
        ValueError, match="env: _DictEnv has Dict observations; gailjax needs a flat"
    ):
        gj.make(_DictEnv(), max_steps=5)
    with pytest.raises(ValueError, match="env: FrozenLake-v1 has Discrete observations"):
        gj.make("FrozenLake-v1")
    with pytest.raises(
        ValueError, match="has a MultiDiscrete action space; gailjax needs Discrete"
    ):
        gj.make(_MultiDiscreteEnv(), max_steps=5)
    wrong = gj.expert_from_function(lambda o: o[:2], obs_dim=3, n_actions=2, name="wrong")
    with pytest.raises(ValueError, match="takes observations of size 3, but gymnasium:CartPole-v1"):
        algorithms.behavioural_cloning(HOST_CARTPOLE, wrong)


def test_a_box_action_host_env_gives_the_jax_rollouts_shapes_and_a_regression_tree():
    controller = gj.controller("Pendulum-v1")
    on_host = rollout.rollout("gymnasium:Pendulum-v1", controller, 0, 2)
    in_jax = rollout.rollout("Pendulum-v1", controller, 0, 2)
    for a, b in zip(on_host[:8], in_jax[:8], strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
    assert on_host.actions.shape == (2, 200, 1) and on_host.actions.dtype == jnp.float32
    ex = algorithms.behavioural_cloning("gymnasium:Pendulum-v1", controller, n_expert_episodes=2)
    assert ex.tree.__class__.__name__ == "DecisionTreeRegressor" and ex.n_expert_pairs == 400


def test_box2d_missing_names_the_extra(monkeypatch):
    def no_box2d(env_id, **kwargs):
        raise gymnasium.error.DependencyNotInstalled("Box2D is not installed, run `pip install`")

    monkeypatch.setattr(gymnasium, "make", no_box2d)
    host.from_id.cache_clear()
    try:
        with pytest.raises(ValueError, match=r'LunarLander-v3 needs Box2D.*gailjax\[box2d\]"$'):
            gj.make("LunarLander-v3")
    finally:
        host.from_id.cache_clear()


def _lander_heuristic(obs):
    """Fire the main engine while falling fast, else nothing: action values for 4 actions."""
    fire = obs[3] < -0.3
    return jnp.where(fire, jnp.array([0.0, 0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0, 0.0]))


def test_lunar_lander_with_its_names_and_a_function_expert():
    pytest.importorskip(
        "Box2D", reason='LunarLander needs the box2d extra: pip install "gailjax[box2d]"'
    )
    spec = gj.make("LunarLander-v3")
    assert spec.on_host and spec.name == "LunarLander-v3" and spec.max_steps == 1000
    assert spec.feature_names[:4] == ("x", "y", "vx", "vy")
    assert spec.feature_names[6:] == ("left leg contact", "right leg contact")
    assert spec.action_names == ("do nothing", "fire left", "fire main", "fire right")
    expert = gj.expert_from_function(_lander_heuristic, obs_dim=8, n_actions=4, name="lander")
    ex = algorithms.behavioural_cloning(spec, expert, depth=1, n_expert_episodes=2)
    assert set(np.unique(ex.expert_data.actions)) <= {0, 2}
    rules = trees.rules(ex.arrays, spec.feature_names, spec.action_names)
    assert "vy" in rules and "fire main" in rules


@pytest.mark.parametrize(
    "env, extra, message",
    [
        ("Nope-v0", [], "env: unknown environment 'Nope-v0'; known: CartPole-v1"),
        ("FrozenLake-v1", [], "env: FrozenLake-v1 has Discrete observations"),
        (HOST_CARTPOLE, ["--algo", "aggrevate"], "aggrevate: gymnasium:CartPole-v1 is a gymnasium"),
        (HOST_CARTPOLE, ["--refine"], "--refine: gymnasium:CartPole-v1 is a gymnasium"),
    ],
)
def test_the_cli_refuses_a_bad_env_in_one_line_before_any_work(
    env, extra, message, tmp_path, capsys
):
    from gailjax import cli

    out = tmp_path / "run"
    assert cli.main(["extract", "--env", env, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and not out.exists()


def test_the_zoo_has_a_lunar_lander_expert_that_lands(capsys):
    """The shipped SB3 PPO (read without PyTorch) lands on gailjax's own host rollout, and
    `gailjax envs` lists it with its recorded gymnasium score."""
    pytest.importorskip("Box2D", reason="LunarLander needs the box2d extra")
    from gailjax import cli

    env = gj.make("LunarLander-v3")
    expert = gj.zoo_expert("LunarLander-v3")
    assert (expert.obs_dim, expert.action_space.n) == (8, env.action_space.n)
    traj = rollout.rollout(env, expert, jax.random.key(3), 3)
    assert float(traj.returns.min()) > 100.0  # recorded: 258.4 +- 20.0, min 210 in gymnasium
    assert cli.main(["envs"]) == 0
    assert "zoo expert: SB3 PPO (LunarLander-v3.zip), return 258.43" in capsys.readouterr().out


def test_a_lunar_lander_tree_replayed_in_gymnasium_scores_what_gailjax_measured():
    """The exported tree, stepped by plain gymnasium from the reset seeds of gailjax's
    evaluation stream, lands every episode with the return gailjax's rollout measured (the same
    physics, the same starts: equal to float32 rounding of the sums, not just statistically)."""
    pytest.importorskip("Box2D", reason="LunarLander needs the box2d extra")
    env = gj.make("LunarLander-v3")
    expert_traj = rollout.rollout(env, gj.zoo_expert("LunarLander-v3"), jax.random.key(5), 2)
    data = rollout.to_dataset(expert_traj)
    tree = trees.fit(data.states, data.actions, max_depth=2, ccp_alpha=0.0)
    key, n = protocol.evaluation_key(0), 4
    ours = rollout.rollout(env, trees.as_policy(tree), key, n)
    policy = gj.to_gymnasium_policy(tree)
    replay = gymnasium.make("LunarLander-v3")
    returns, lengths = [], []
    for seed in host.reset_seeds(key, n):
        obs, _ = replay.reset(seed=int(seed))
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, _ = replay.step(policy(obs))
            total, steps, done = total + reward, steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    np.testing.assert_array_equal(np.asarray(ours.mask).sum(axis=1), lengths)
    np.testing.assert_allclose(np.asarray(ours.returns), returns, rtol=1e-5, atol=1e-3)
    assert len(set(np.round(returns, 3))) == n  # four different episodes, not one repeated
