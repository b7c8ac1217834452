"""Any gymnax environment: every id gymnax knows whose observation flattens to a vector, generic
names unless the user gives them, a clear refusal for the others, the same rollout and
algorithms."""

import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gailjax as gj
from gailjax import envs, protocol, rollout
from gailjax.algorithms import behavioural_cloning


def _go_right(obs):
    del obs
    return jnp.array([0.0, 1.0])  # q-values: action 1 is better everywhere


def test_a_gymnax_grid_env_is_flattened_with_generic_names():
    spec = envs.make("DeepSea-bsuite")  # 8x8 grid observations, 8-step episodes
    assert spec.backend == "jax" and spec.name == "DeepSea-bsuite"
    assert spec.obs_dim == 64 and spec.feature_names[:3] == ("x0", "x1", "x2")
    assert spec.action_names == ("action 0", "action 1") and spec.max_steps == 8
    inner, params = gymnax.make("DeepSea-bsuite")
    obs, _ = spec.env.reset_env(jax.random.key(3), spec.params)
    raw, _ = inner.reset_env(jax.random.key(3), params)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(raw, np.float32).reshape(-1))
    assert envs.make("gymnax:DeepSea-bsuite").env is spec.env  # one instance: shared compiles
    traj = rollout.rollout(spec, gj.expert_from_function(_go_right, obs_dim=64, n_actions=2), 0, 4)
    assert traj.obs.shape == (4, 8, 64) and traj.obs.dtype == jnp.float32
    assert np.asarray(traj.lengths).tolist() == [8, 8, 8, 8]


def test_the_users_names_replace_the_generic_ones_and_are_checked():
    spec = envs.make("UmbrellaChain-bsuite", feature_names=["a", "b", "c"], action_names=["l", "r"])
    assert spec.feature_names == ("a", "b", "c") and spec.action_names == ("l", "r")
    with pytest.raises(ValueError, match="feature_names: 2 names given but UmbrellaChain-bsuite"):
        envs.make("UmbrellaChain-bsuite", feature_names=["a", "b"])


def test_a_scalar_integer_observation_becomes_one_float_feature():
    spec = envs.make("FrozenLake-misc")
    assert spec.obs_dim == 1 and spec.feature_names == ("x0",)
    traj = rollout.rollout(spec, gj.policies.from_function(lambda o: jnp.int32(2)), 1, 2)
    assert traj.obs.dtype == jnp.float32 and traj.obs.shape == (2, 100, 1)


def test_the_gymnax_prefix_keeps_the_registry_env_and_refuses_an_unknown_id():
    assert envs.make("gymnax:CartPole-v1").env is envs.make("CartPole-v1").env
    with pytest.raises(ValueError, match="env: gymnax has no environment 'LunarLander-v3'"):
        envs.make("gymnax:LunarLander-v3")


class _DictObservations(gymnax.environments.bsuite.catch.Catch):
    def reset_env(self, key, params):
        obs, state = super().reset_env(key, params)
        return {"board": obs}, state


def test_an_observation_that_is_not_one_array_is_refused():
    with pytest.raises(ValueError, match="gives dict observations; gailjax needs one array"):
        envs.make(_DictObservations())


def _go_right_expert():
    return gj.expert_from_function(_go_right, obs_dim=64, n_actions=2, name="go right")


def test_bc_on_a_bsuite_env():
    ex = behavioural_cloning("DeepSea-bsuite", _go_right_expert(), depth=1, n_expert_episodes=2)
    assert ex.tree.n_features_in_ == 64 and ex.n_expert_pairs == 16
    np.testing.assert_array_equal(ex.tree.predict(np.zeros((3, 64), np.float32)), [1, 1, 1])


@pytest.mark.slow  # ~35 s on 2 shared cores: the protocol's programs compiled for a new env
def test_the_protocol_on_a_bsuite_env():
    expert = _go_right_expert()
    ex = behavioural_cloning("DeepSea-bsuite", expert, depth=1, n_expert_episodes=2, seed=2)
    ev = protocol.evaluate_tree("DeepSea-bsuite", expert, ex, seed=2, n_episodes=3)
    assert ev.record.fidelity_expert_states == 1.0  # one action everywhere: a stump copies it
