"""gailjax.rollout: bookkeeping checked by hand on a toy environment, and on CartPole."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from gymnax.environments import environment, spaces

from gailjax import envs, policies, rollout, trees
from gailjax.diagnostics import count_compilations


@struct.dataclass
class CounterState(environment.EnvState):
    x: jax.Array
    time: int


@struct.dataclass
class CounterParams(environment.EnvParams):
    goal: int = 3
    max_steps_in_episode: int = 6


class Counter(environment.Environment):
    """x starts at 0 or 1; action 1 adds 1, action 0 subtracts 1; reward x_{t+1}; ends at x = 3."""

    @property
    def default_params(self):
        return CounterParams()

    def reset_env(self, key, params):
        state = CounterState(x=jax.random.randint(key, (), 0, 2), time=0)
        return self.get_obs(state), state

    def step_env(self, key, state, action, params):
        x = state.x + 2 * action - 1
        state = CounterState(x=x, time=state.time + 1)
        terminated = x >= params.goal
        return self.get_obs(state), state, x.astype(jnp.float32), terminated, {}

    def get_obs(self, state, params=None, key=None):
        return jnp.array([state.x, state.time], jnp.float32)

    def is_terminated(self, state, params):
        return state.x >= params.goal

    def action_space(self, params=None):
        return spaces.Discrete(2)


COUNTER = envs.make(Counter(), feature_names=["x", "t"], action_names=["down", "up"])


def up(obs):
    return jnp.int32(1)


def down(obs):
    return jnp.int32(0)


def zigzag(obs):  # up at even times, down at odd ones
    return (obs[1] % 2 == 0).astype(jnp.int32)


def _episodes(fn, n=16):
    traj = rollout.rollout(COUNTER, policies.from_function(fn), 0, n)
    return jax.tree.map(np.asarray, traj)


def test_terminating_episodes_by_hand():
    traj = _episodes(up)
    for e in range(traj.obs.shape[0]):
        x0 = int(traj.obs[e, 0, 0])
        assert x0 in (0, 1)
        length = 3 - x0  # up, up, ... until x == 3
        expected_rewards = np.arange(x0 + 1, 4, dtype=np.float32)
        assert traj.lengths[e] == length
        np.testing.assert_array_equal(traj.mask[e], np.arange(6) < length)
        np.testing.assert_array_equal(traj.rewards[e, :length], expected_rewards)
        assert np.all(traj.rewards[e, length:] == 0)
        assert traj.returns[e] == expected_rewards.sum()
        np.testing.assert_array_equal(traj.terminated[e], np.arange(6) == length - 1)
        # (s_t, a_t): the state in which the action was taken
        np.testing.assert_array_equal(traj.obs[e, :length, 0], np.arange(x0, 3))
        np.testing.assert_array_equal(traj.obs[e, :length, 1], np.arange(length))
        np.testing.assert_array_equal(traj.next_obs[e, :length, 0], np.arange(x0 + 1, 4))
    assert set(traj.obs[:, 0, 0]) == {0.0, 1.0}  # both kinds of episode were in the batch


def test_truncated_episodes_by_hand():
    traj = _episodes(down)
    for e in range(traj.obs.shape[0]):
        x0 = int(traj.obs[e, 0, 0])
        assert traj.lengths[e] == 6  # the step limit
        assert traj.mask[e].all() and not traj.terminated[e].any()
        np.testing.assert_array_equal(traj.obs[e, :, 0], x0 - np.arange(6))
        assert traj.returns[e] == sum(x0 - k for k in range(1, 7))


def test_action_is_paired_with_the_state_it_was_chosen_in():
    traj = _episodes(zigzag)
    np.testing.assert_array_equal(traj.actions, (traj.obs[..., 1] % 2 == 0).astype(np.int32))
    data = rollout.to_dataset(traj)
    np.testing.assert_array_equal(data.actions, (data.states[:, 1] % 2 == 0).astype(np.int32))
    # next_state pairing shifts by one: the state after the action, with that action
    shifted = rollout.to_dataset(traj, pairing="next_state")
    np.testing.assert_array_equal(shifted.states[:, 1], data.states[:, 1] + 1)
    np.testing.assert_array_equal(shifted.actions, data.actions)


def test_cartpole_bookkeeping():
    pol = policies.controller("CartPole-v1")
    traj = jax.tree.map(np.asarray, rollout.rollout("CartPole-v1", pol, 1, 8))
    # a tree fitted on a short episode falls: a mix of terminated episodes
    data = rollout.to_dataset(traj)
    weak = trees.as_policy(trees.fit(data.states[:30], data.actions[:30], max_depth=1))
    short = jax.tree.map(np.asarray, rollout.rollout("CartPole-v1", weak, 1, 8))
    for tr in (traj, short):
        for e in range(8):
            n = tr.lengths[e]
            np.testing.assert_array_equal(tr.mask[e], np.arange(500) < n)  # a prefix
            np.testing.assert_array_equal(tr.obs[e, 1:n], tr.next_obs[e, : n - 1])
            assert tr.returns[e] == n == tr.rewards[e].sum()  # +1 per step, including the last
            assert tr.terminated[e].sum() == (n < 500)
            if n < 500:
                assert tr.terminated[e, n - 1]
    assert np.all(traj.lengths == 500)
    assert np.all(short.lengths < 500)
    assert len(data) == traj.mask.sum() == 8 * 500
    assert data.states.dtype == np.float32 and data.actions.dtype == np.int32


def test_same_key_same_episodes_different_key_different_episodes():
    pol = policies.controller("MountainCar-v0")
    a = rollout.rollout("MountainCar-v0", pol, 5, 4)
    b = rollout.rollout("MountainCar-v0", pol, jax.random.key(5), 4)
    c = rollout.rollout("MountainCar-v0", pol, 6, 4)
    np.testing.assert_array_equal(a.obs, b.obs)
    assert not np.array_equal(a.obs[:, 0], c.obs[:, 0])


def test_refitted_trees_of_one_depth_compile_once():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 4)).astype(np.float32) * 0.1

    def make(i):
        labels = (X[:, i % 4] > 0.01 * i).astype(int)
        return trees.as_policy(trees.fit(X, labels, max_depth=3, random_state=i))

    policies_ = [make(i) for i in range(9)]
    deeper = trees.as_policy(trees.fit(X, (X[:, 0] > 0).astype(int), max_depth=4))
    keys = [jax.random.key(i) for i in range(9)]
    rollout.rollout("CartPole-v1", policies_[0], keys[0], 32)  # compile for this shape
    with count_compilations() as compiled:
        returns = [
            float(np.asarray(rollout.rollout("CartPole-v1", p, k, 32).returns).mean())
            for p, k in zip(policies_[1:], keys[1:], strict=True)
        ]
    assert compiled[0] == 0
    assert len(set(returns)) > 1  # they really were different trees
    # a different depth is a different shape: a new compilation
    with count_compilations() as compiled:
        rollout.rollout("CartPole-v1", deeper, keys[0], 32)
    assert compiled[0] >= 1


# --- bad input ------------------------------------------------------------------------------------


def test_policy_returning_a_vector_is_an_error():
    bad = policies.from_function(lambda obs: jnp.zeros(2, jnp.int32), name="vector policy")
    with pytest.raises(
        ValueError, match=r"policy 'vector policy' returned an action of shape \(2,\)"
    ):
        rollout.rollout("CartPole-v1", bad, 0, 2)


def test_policy_returning_floats_is_an_error():
    bad = policies.from_function(lambda obs: obs[0], name="float policy")
    with pytest.raises(
        TypeError, match="policy 'float policy' returned an action of dtype float32"
    ):
        rollout.rollout("CartPole-v1", bad, 0, 2)


def test_out_of_range_action_is_an_error():
    bad = policies.from_function(lambda obs: jnp.int32(3), name="three")
    with pytest.raises(ValueError, match="policy 'three' chose action 3, outside CartPole-v1's 2"):
        rollout.rollout("CartPole-v1", bad, 0, 2)


def test_not_a_policy_and_bad_counts():
    with pytest.raises(TypeError, match="policy: expected a gailjax Policy"):
        rollout.rollout("CartPole-v1", lambda obs: 0, 0, 2)
    for n in (0, -3, 2.0):
        with pytest.raises(ValueError, match="n_episodes"):
            rollout.rollout("CartPole-v1", policies.controller("CartPole-v1"), 0, n)
    with pytest.raises(ValueError, match="pairing"):
        rollout.to_dataset(rollout.rollout(COUNTER, policies.from_function(up), 0, 1), "s_t")


def test_initial_buffer_and_host_stacking_match_the_eager_forms():
    # rollout.initial_buffer (one program) holds what empty_buffer + append_pairs hold, for
    # both pairings; stack_members stacks on the host what jnp.stack stacks, keys included
    spec = envs.make("CartPole-v1")
    traj = rollout.rollout(spec, policies.controller("CartPole-v1"), 0, 3)
    for pairing in ("state", "next_state"):
        eager = rollout.append_pairs(
            rollout.empty_buffer(2000, spec.obs_dim),
            rollout.paired_states(traj, pairing),
            traj.actions,
            traj.mask,
        )
        jitted = rollout.initial_buffer(2000, traj, pairing)
        assert int(jitted.count) == int(np.asarray(traj.mask).sum()) > 0
        for a, b in zip(jitted, eager, strict=True):
            assert a.dtype == b.dtype and np.array_equal(np.asarray(a), np.asarray(b))
    items = [
        {"x": jnp.arange(3.0) + i, "n": jnp.int32(i), "key": jax.random.key(i)} for i in range(4)
    ]
    stacked = rollout.stack_members(items)
    assert stacked["x"].shape == (4, 3) and stacked["n"].dtype == jnp.int32
    for name in ("x", "n"):
        assert np.array_equal(
            np.asarray(stacked[name]), np.stack([np.asarray(i[name]) for i in items])
        )
    assert np.array_equal(
        jax.random.key_data(stacked["key"]),
        jax.random.key_data(jnp.stack([i["key"] for i in items])),
    )
