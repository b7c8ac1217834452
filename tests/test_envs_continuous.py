"""gailjax.envs, continuous actions: Pendulum-v1 and MountainCarContinuous-v0 in the registry,
and their dynamics against gymnasium's (single steps exactly up to float32, episodes
statistically)."""

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import envs, metrics, policies, rollout


@pytest.mark.parametrize(
    "name, obs_dim, action, bounds, max_steps",
    [
        ("Pendulum-v1", 3, "torque", (-2.0, 2.0), 200),
        ("MountainCarContinuous-v0", 2, "force", (-1.0, 1.0), 999),
    ],
)
def test_registry_names_bounds_and_limits(name, obs_dim, action, bounds, max_steps):
    spec = envs.make(name)
    assert spec.continuous and spec.obs_dim == obs_dim and spec.max_steps == max_steps
    assert spec.action_names == (action,) and spec.action_dim == 1
    assert (spec.action_low, spec.action_high) == ((bounds[0],), (bounds[1],))
    np.testing.assert_array_equal(spec.action_range, [bounds[1] - bounds[0]])
    assert name in envs.CONTINUOUS_ENV_NAMES and name in envs.ALL_ENV_NAMES
    assert name not in envs.ENV_NAMES  # the discrete ones, as before
    assert not envs.make("CartPole-v1").continuous


def _random_states(name, rng, n):
    if name == "Pendulum-v1":
        return np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-8, 8, n)], axis=1)
    # positions up to the walls (and exactly at them), velocities to the speed limit
    pos = rng.uniform(-1.25, 0.6, n)
    pos[: n // 10] = -1.2
    return np.stack([pos, rng.uniform(-0.07, 0.07, n)], axis=1)


def _gymnax_state(name, template, s):
    s = jnp.asarray(s, jnp.float32)
    if name == "Pendulum-v1":
        return template.replace(theta=s[0], theta_dot=s[1])
    return template.replace(position=s[0], velocity=s[1])


@pytest.mark.parametrize("name", envs.CONTINUOUS_ENV_NAMES)
def test_single_steps_match_gymnasium(name):
    """From identical states and actions (inside and outside the box), one step of gymnax ==
    one step of gymnasium: observation, reward and termination."""
    spec = envs.make(name)
    ref = gymnasium.make(name).unwrapped
    ref.reset(seed=0)
    _, template = spec.env.reset_env(jax.random.key(0), spec.params)
    step = jax.jit(lambda st, a: spec.env.step_env(jax.random.key(1), st, a, spec.params))
    rng = np.random.default_rng(0)
    high = spec.action_high[0]
    n_terminal = 0
    for s in _random_states(name, rng, 300):
        for a in (-1.5 * high, -high, rng.uniform(-high, high), 0.0, high, 1.3 * high):
            s32 = s.astype(np.float32).astype(np.float64)
            ref.state = s32.astype(ref.state.dtype)
            action = np.array([a], np.float32)
            obs_ref, reward_ref, terminated_ref, _, _ = ref.step(action)
            obs, _, reward, terminated, _ = step(_gymnax_state(name, template, s32), action)
            np.testing.assert_allclose(np.asarray(obs), obs_ref, rtol=1e-5, atol=2e-5)
            np.testing.assert_allclose(float(reward), reward_ref, rtol=1e-5, atol=1e-5)
            assert bool(terminated) == terminated_ref
            n_terminal += terminated_ref
    if name == "MountainCarContinuous-v0":
        assert n_terminal > 0


def test_gymnax_mountain_car_continuous_wall_differs_and_ours_is_gymnasiums():
    """The one line gailjax's ContinuousMountainCar changes: at the left wall with negative
    velocity gymnasium (and gailjax) stop the car; gymnax 1.0.1 keeps the velocity."""
    theirs, params = gymnax.make("MountainCarContinuous-v0")
    ours = envs.make("MountainCarContinuous-v0")
    _, template = theirs.reset_env(jax.random.key(0), params)
    state = template.replace(position=jnp.float32(-1.19), velocity=jnp.float32(-0.05))
    action = jnp.array([0.0])
    _, s_theirs, *_ = theirs.step_env(jax.random.key(0), state, action, params)
    _, s_ours, *_ = ours.env.step_env(jax.random.key(0), state, action, ours.params)
    assert float(s_theirs.position) == float(s_ours.position) == np.float32(-1.2)
    assert float(s_theirs.velocity) < 0 and float(s_ours.velocity) == 0.0


def _pendulum_numpy(o):
    """numpy twin of policies.pendulum_controller."""
    theta = np.arctan2(o[1], o[0])
    energy = 0.5 * o[2] ** 2 + 15.0 * np.cos(theta)
    pump = 2.0 * np.sign(o[2] * (15.0 - energy) + 1e-6)
    u = -10.0 * theta - 2.0 * o[2] if o[0] > 0.85 else pump
    return np.array([np.clip(u, -2.0, 2.0)], np.float32)


NUMPY_CONTROLLERS = {
    "Pendulum-v1": _pendulum_numpy,
    "MountainCarContinuous-v0": lambda o: np.array([1.0 if o[1] >= 0 else -1.0], np.float32),
}


@pytest.mark.slow  # ~8 s for both on 2 shared cores; the single-step parity above is exact
@pytest.mark.parametrize("name, n_ref", [("Pendulum-v1", 20), ("MountainCarContinuous-v0", 15)])
def test_episode_returns_agree_statistically(name, n_ref):
    """The built-in controller scores the same in gymnax (batched) and gymnasium (stepped)."""
    controller = NUMPY_CONTROLLERS[name]
    ref = gymnasium.make(name)
    ref_returns = []
    for episode in range(n_ref):
        obs, _ = ref.reset(seed=1000 + episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = ref.step(controller(obs))
            total += reward
            done = terminated or truncated
        ref_returns.append(total)
    ref_returns = np.array(ref_returns)
    ours = metrics.episode_returns(name, policies.controller(name), 0, 200).returns
    se = np.sqrt(ours.var() / ours.size + ref_returns.var() / ref_returns.size)
    assert abs(ours.mean() - ref_returns.mean()) <= 4 * se + 0.05, (ours.mean(), ref_returns.mean())


@pytest.mark.slow  # guards the statistical test's numpy twins; slow with it
@pytest.mark.parametrize("name", envs.CONTINUOUS_ENV_NAMES)
def test_numpy_twins_are_the_builtin_controllers(name):
    spec = envs.make(name)
    states = np.random.default_rng(1).normal(size=(300, spec.obs_dim)).astype(np.float32)
    states[:, -1] *= 0.05 if name == "MountainCarContinuous-v0" else 3.0
    pol = policies.controller(name)
    ours = np.asarray(metrics.policy_actions(pol, jnp.asarray(states), jax.random.key(0), 1))
    np.testing.assert_allclose(ours, [NUMPY_CONTROLLERS[name](s) for s in states], atol=1e-5)


def test_continuous_rollout_records_float_actions_in_the_box():
    spec = envs.make("Pendulum-v1")
    traj = rollout.rollout(spec, policies.controller("Pendulum-v1"), 0, 4)
    assert traj.actions.shape == (4, 200, 1) and traj.actions.dtype == jnp.float32
    data = rollout.to_dataset(traj)
    assert data.actions.shape == (800, 1) and data.actions.dtype == np.float32
    assert np.all(np.abs(data.actions) <= 2.0)


def test_an_unclipped_or_misshapen_continuous_policy_is_an_error():
    wild = policies.from_function(lambda obs: jnp.array([5.0]), name="wild")
    with pytest.raises(ValueError, match=r"outside Pendulum-v1's box .*clip it"):
        rollout.rollout("Pendulum-v1", wild, 0, 2)
    scalar = policies.from_function(lambda obs: jnp.float32(1.0), name="scalar")
    with pytest.raises(ValueError, match=r"a continuous action is a vector of shape \(1,\)"):
        rollout.rollout("Pendulum-v1", scalar, 0, 2)
