"""The expert contract and its adapters, the DQN trainer, and the shipped zoo."""

import json

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import envs, metrics, policies, rollout
from gailjax.diagnostics import count_compilations
from gailjax.experts import dqn, zoo

# --- adapters ----------------------------------------------------------------------------------


def linear_q(obs):
    """Q-values of the CartPole controller's linear rule: push toward the falling side."""
    score = obs[2] + 0.5 * obs[3] + 0.01 * obs[0] + 0.1 * obs[1]
    return jnp.stack([-score, score])


class TinyQ(nn.Module):
    @nn.compact
    def __call__(self, obs):
        return nn.Dense(2)(obs)


def test_jax_function_expert():
    expert = policies.expert_from_function(linear_q, obs_dim=4, n_actions=2, name="linear")
    states = jnp.asarray(np.random.default_rng(0).normal(size=(256, 4)), jnp.float32)
    values = jax.vmap(expert.values)(states)
    np.testing.assert_array_equal(
        metrics.policy_actions(expert, states, jax.random.key(0)), jnp.argmax(values, axis=1)
    )
    controller = policies.controller("CartPole-v1")
    assert (
        metrics.fidelity(
            expert, states, metrics.policy_actions(controller, states, jax.random.key(0))
        )
        == 1.0
    )
    assert metrics.episode_returns("CartPole-v1", expert, 0, 10).mean == 500.0


def test_flax_expert_and_probabilities():
    module = TinyQ()
    params = module.init(jax.random.key(0), jnp.zeros(4))
    expert = policies.expert_from_flax(module, params, obs_dim=4, n_actions=2, kind="logits")
    obs = jnp.array([0.1, -0.2, 0.03, 0.4])
    np.testing.assert_allclose(expert.values(obs), module.apply(params, obs))
    np.testing.assert_allclose(
        expert.action_probabilities(obs), jax.nn.softmax(module.apply(params, obs))
    )
    traj = rollout.rollout("CartPole-v1", expert, 0, 4)
    mask = np.asarray(traj.mask)
    expected = np.argmax(np.asarray(jax.vmap(jax.vmap(expert.values))(traj.obs)), axis=-1)
    np.testing.assert_array_equal(np.asarray(traj.actions)[mask], expected[mask])


def test_numpy_expert_is_called_once_per_step_for_the_whole_batch():
    calls = []

    def numpy_q(batch):  # what a PyTorch model behind torch.no_grad() would look like
        calls.append(batch.shape)
        score = batch[:, 2] + 0.5 * batch[:, 3] + 0.01 * batch[:, 0] + 0.1 * batch[:, 1]
        return np.stack([-score, score], axis=1)

    expert = policies.expert_from_numpy(numpy_q, obs_dim=4, n_actions=2, name="numpy q")
    calls.clear()
    traj = rollout.rollout("CartPole-v1", expert, 0, 16)
    assert len(calls) == 500  # one host call per time step, not per episode
    assert all(shape == (16, 4) for shape in calls)
    jax_expert = policies.expert_from_function(linear_q, obs_dim=4, n_actions=2)
    np.testing.assert_array_equal(
        traj.actions, rollout.rollout("CartPole-v1", jax_expert, 0, 16).actions
    )


@pytest.mark.parametrize("adapter", ["function", "numpy"])
def test_wrong_number_of_actions_names_expert_and_shapes(adapter):
    if adapter == "function":
        make = lambda: policies.expert_from_function(  # noqa: E731
            lambda o: jnp.zeros(3), obs_dim=4, n_actions=2, name="three actions"
        )
        message = r"expert 'three actions': expected 2 action values per state \(shape \(2,\)\), got shape \(3,\)"
    else:
        make = lambda: policies.expert_from_numpy(  # noqa: E731
            lambda b: np.zeros((len(b), 3)), obs_dim=4, n_actions=2, name="three actions"
        )
        message = r"expert 'three actions': for observations of shape \(4, 4\) it returned shape \(4, 3\); expected \(4, 2\)"
    with pytest.raises(ValueError, match=message):
        make()


def test_wrong_observation_size_names_expert_and_shapes():
    def needs_six(obs):
        return jnp.zeros(2) + jnp.dot(obs, jnp.ones(6))

    with pytest.raises(
        ValueError, match=r"expert 'needs_six': calling it on observations of shape \(4,\) failed"
    ):
        policies.expert_from_function(needs_six, obs_dim=4, n_actions=2)
    cartpole_expert = policies.expert_from_function(linear_q, obs_dim=4, n_actions=2, name="cp")
    with pytest.raises(
        ValueError,
        match="expert 'cp' takes observations of size 4, but MountainCar-v0 gives size 2",
    ):
        policies.check_expert_for_env(cartpole_expert, envs.make("MountainCar-v0"))
    with pytest.raises(ValueError, match="expert 'cp' has 2 actions, but Acrobot-v1 has 3"):
        policies.check_expert_for_env(
            policies.expert_from_function(
                lambda o: jnp.zeros(2), obs_dim=6, n_actions=2, name="cp"
            ),
            envs.make("Acrobot-v1"),
        )


@pytest.mark.parametrize("adapter", ["function", "numpy"])
def test_non_finite_values_are_an_error(adapter):
    if adapter == "function":
        with pytest.raises(ValueError, match="expert 'nan q': returned non-finite action values"):
            policies.expert_from_function(
                lambda o: jnp.full(2, jnp.nan), obs_dim=4, n_actions=2, name="nan q"
            )
    else:
        with pytest.raises(ValueError, match="expert 'inf q': returned non-finite action values"):
            policies.expert_from_numpy(
                lambda b: np.full((len(b), 2), np.inf), obs_dim=4, n_actions=2, name="inf q"
            )


def test_bad_kind_and_sizes():
    with pytest.raises(ValueError, match="kind"):
        policies.expert_from_function(linear_q, obs_dim=4, n_actions=2, kind="advantages")
    with pytest.raises(ValueError, match="obs_dim"):
        policies.expert_from_function(linear_q, obs_dim=0, n_actions=2)


# --- the DQN trainer ---------------------------------------------------------------------------

TINY = dqn.DQNConfig(
    total_steps=4096,
    n_envs=8,
    buffer_size=2048,
    batch_size=32,
    learning_starts=512,
    n_evals=2,
    eval_episodes=4,
    hidden=(16,),
)


def test_dqn_same_seed_same_parameters():
    a = dqn.train("CartPole-v1", TINY, seed=3)
    b = dqn.train("CartPole-v1", TINY, seed=3)
    c = dqn.train("CartPole-v1", TINY, seed=4)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(x, y)
    assert not all(
        np.array_equal(x, y)
        for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(c.params), strict=True)
    )
    assert a.eval_returns.shape == (2,) and a.best_eval_return == a.eval_returns.max()


def test_td_targets_bootstrap_through_truncation_only():
    rewards = jnp.array([1.0, 1.0, -1.0])
    terminated = jnp.array([False, True, False])  # the first and last may be time-limit cuts
    online = jnp.array([[0.0, 5.0], [9.0, 0.0], [2.0, 1.0]])
    target = jnp.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    y = dqn.double_dqn_targets(rewards, terminated, online, target, 0.5)
    # online picks the action, the target network values it; termination alone cuts it
    np.testing.assert_allclose(y, [1.0 + 0.5 * 20.0, 1.0, -1.0 + 0.5 * 50.0])


def test_dqn_learns_something_on_a_small_budget():
    config = dqn.DQNConfig(
        total_steps=40_000, n_envs=16, n_evals=4, eval_episodes=16, updates_per_step=2
    )
    result = dqn.train("CartPole-v1", config, seed=0)
    random_return = 22.0  # a uniformly random CartPole policy lasts about 22 steps
    assert result.best_eval_return > 3 * random_return


# --- the zoo ----------------------------------------------------------------------------------

TARGETS = {"CartPole-v1": 499.0, "MountainCar-v0": -110.0, "Acrobot-v1": -80.0}


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_zoo_expert_reaches_its_recorded_return(name):
    meta = zoo.read_metadata(zoo.zoo_path(name))
    recorded = meta["evaluation"]
    assert meta["env"] == name and recorded["n_episodes"] == 100
    assert recorded["mean"] >= TARGETS[name]
    expert = zoo.zoo_expert(name)
    again = metrics.episode_returns(name, expert, recorded["seed"] + 1, 100)  # fresh episodes
    noise = 4 * np.sqrt(2) * max(recorded["std"], again.std) / np.sqrt(100)
    assert abs(again.mean - recorded["mean"]) <= noise + 1e-9, (again.mean, recorded["mean"])
    assert expert.kind == "q_values" and expert.n_actions == envs.make(name).n_actions


def test_zoo_metadata_is_complete():
    for name in envs.ENV_NAMES:
        meta = json.loads(zoo.metadata_path(zoo.zoo_path(name)).read_text())
        config, seed = zoo.ZOO_CONFIGS[name]
        assert meta["training"]["seed"] == seed
        assert meta["training"]["config"]["total_steps"] == config.total_steps
        assert tuple(meta["network"]["hidden"]) == config.hidden
        assert meta["versions"]["jax"]


def test_save_and_load_round_trip(tmp_path):
    # CartPole-v1 and TINY, as test_dqn_same_seed_same_parameters: the trainer compiles once
    result = dqn.train("CartPole-v1", TINY, seed=1)
    path = tmp_path / "cp.msgpack"
    meta = zoo.save(path, envs.make("CartPole-v1"), result, TINY, 1)
    loaded = zoo.load(path)
    states = jnp.asarray(np.random.default_rng(0).normal(size=(100, 4)) * 0.1, jnp.float32)
    np.testing.assert_array_equal(
        jax.vmap(loaded.values)(states), jax.vmap(result.expert.values)(states)
    )
    assert (
        meta["evaluation"]["mean"]
        == metrics.episode_returns("CartPole-v1", loaded, zoo.EVAL_SEED, 100).mean
    )


def test_resolve_expert_errors(tmp_path):
    with pytest.raises(ValueError, match="expert: expected 'zoo', 'controller' or a .msgpack"):
        zoo.resolve_expert("expert.pt", "CartPole-v1")
    with pytest.raises(FileNotFoundError, match="expert: no such file"):
        zoo.resolve_expert(str(tmp_path / "missing.msgpack"), "CartPole-v1")
    with pytest.raises(ValueError, match="was trained on CartPole-v1, not Acrobot-v1"):
        zoo.resolve_expert(str(zoo.zoo_path("CartPole-v1")), "Acrobot-v1")
    lone = tmp_path / "lone.msgpack"
    lone.write_bytes(zoo.zoo_path("CartPole-v1").read_bytes())
    with pytest.raises(FileNotFoundError, match="lone.json is missing"):
        zoo.resolve_expert(str(lone), "CartPole-v1")
    assert zoo.resolve_expert("controller", "CartPole-v1").name == "CartPole-v1 controller"


def test_load_checks_the_file_against_its_metadata_without_running_the_network(tmp_path):
    import flax.serialization

    source = zoo.zoo_path("CartPole-v1")
    meta = json.loads(source.with_suffix(".json").read_text())
    wider = dict(meta, network={**meta["network"], "hidden": [64, 64]})
    (tmp_path / "wider.msgpack").write_bytes(source.read_bytes())
    (tmp_path / "wider.json").write_text(json.dumps(wider))
    with pytest.raises(ValueError, match=r"does not match its metadata's network: .* has shape"):
        zoo.load(tmp_path / "wider.msgpack")
    params = flax.serialization.msgpack_restore(source.read_bytes())
    leaves, treedef = jax.tree.flatten(params)
    leaves[0] = np.full_like(leaves[0], np.nan)
    (tmp_path / "nan.msgpack").write_bytes(
        flax.serialization.msgpack_serialize(jax.tree.unflatten(treedef, leaves))
    )
    (tmp_path / "nan.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="non-finite parameters"):
        zoo.load(tmp_path / "nan.msgpack")
    with count_compilations() as compiled:  # loading compiles nothing
        zoo.load(source)
    assert compiled[0] == 0


@pytest.mark.slow
def test_train_expert_reproduces_the_zoo_bit_for_bit(tmp_path):
    """`gailjax train-expert` with the zoo seed gives the shipped parameters (same software and
    CPU kind; XLA may round differently elsewhere, hence not in the default run)."""
    path = tmp_path / "mc.msgpack"
    zoo.train_and_save("MountainCar-v0", path)
    assert path.read_bytes() == zoo.zoo_path("MountainCar-v0").read_bytes()
