"""gailjax.envs: the registry, and parity of the gymnax dynamics with gymnasium's."""

import subprocess
import sys

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import envs, metrics, policies


def test_unknown_env_lists_known_names():
    with pytest.raises(ValueError, match="env: unknown environment 'CartPole-v9'") as err:
        envs.make("CartPole-v9")
    for name in envs.ENV_NAMES:
        assert name in str(err.value)


def test_not_an_env_is_a_type_error():
    with pytest.raises(TypeError, match="env"):
        envs.make(42)


@pytest.mark.parametrize(
    "name, obs_dim, n_actions, max_steps",
    [("CartPole-v1", 4, 2, 500), ("MountainCar-v0", 2, 3, 200), ("Acrobot-v1", 6, 3, 500)],
)
def test_registry_names_and_limits(name, obs_dim, n_actions, max_steps):
    spec = envs.make(name)
    assert spec.obs_dim == obs_dim and spec.n_actions == n_actions
    assert spec.max_steps == max_steps
    assert len(set(spec.feature_names)) == obs_dim
    assert envs.make(name).env is spec.env  # one instance per name: compiled code is shared


def test_names_used_in_reports():
    spec = envs.make("CartPole-v1")
    assert "pole angular velocity" in spec.feature_names
    assert spec.action_names == ("push left", "push right")


def test_user_gymnax_env_with_own_params_and_names():
    env, params = gymnax.make("MountainCar-v0")
    params = params.replace(max_steps_in_episode=50)
    spec = envs.make(env, params, feature_names=["pos", "vel"], action_names=["L", "0", "R"])
    assert spec.max_steps == 50 and spec.feature_names == ("pos", "vel")
    traj = __import__("gailjax").rollout.rollout(spec, policies.controller("MountainCar-v0"), 0, 3)
    assert int(traj.lengths.max()) <= 50


def test_wrong_number_of_names():
    env, params = gymnax.make("CartPole-v1")
    with pytest.raises(ValueError, match="feature_names: 3 names"):
        envs.make(env, params, feature_names=["a", "b", "c"])
    with pytest.raises(ValueError, match="action_names"):
        envs.make(env, params, action_names=["only one"])


# --- parity with gymnasium ------------------------------------------------------------------------


def _random_states(name, rng, n):
    if name == "CartPole-v1":
        high = np.array([2.3, 2.0, 0.2, 2.5])
        return rng.uniform(-high, high, size=(n, 4))
    if name == "MountainCar-v0":
        return np.stack([rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n)], axis=1)
    return np.concatenate(
        [
            rng.uniform(-np.pi, np.pi, (n, 2)),
            rng.uniform(-4, 4, (n, 1)),
            rng.uniform(-9, 9, (n, 1)),
        ],
        axis=1,
    )


def _gymnax_state(name, template, s):
    s = jnp.asarray(s, jnp.float32)
    if name == "CartPole-v1":
        return template.replace(x=s[0], x_dot=s[1], theta=s[2], theta_dot=s[3])
    if name == "MountainCar-v0":
        return template.replace(position=s[0], velocity=s[1])
    return template.replace(joint_angle1=s[0], joint_angle2=s[1], velocity_1=s[2], velocity_2=s[3])


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_single_steps_match_gymnasium(name):
    """From identical states, one step of gymnax == one step of gymnasium (float32 vs float64)."""
    spec = envs.make(name)
    ref = gymnasium.make(name).unwrapped
    ref.reset(seed=0)
    _, template = spec.env.reset_env(jax.random.key(0), spec.params)
    step = jax.jit(lambda st, a: spec.env.step_env(jax.random.key(1), st, a, spec.params))
    rng = np.random.default_rng(0)
    n_terminal = 0
    for s in _random_states(name, rng, 200):
        for action in range(spec.n_actions):
            # gymnax computes in float32: start both from the same float32-representable state
            s32 = s.astype(np.float32).astype(np.float64)
            ref.state = s32.copy()
            if hasattr(ref, "steps_beyond_terminated"):
                ref.steps_beyond_terminated = None
            obs_ref, reward_ref, terminated_ref, _, _ = ref.step(action)
            obs, _, reward, terminated, _ = step(_gymnax_state(name, template, s32), action)
            np.testing.assert_allclose(np.asarray(obs), obs_ref, rtol=1e-5, atol=2e-5)
            assert float(reward) == reward_ref
            assert bool(terminated) == terminated_ref
            n_terminal += terminated_ref
    if name != "Acrobot-v1":  # random Acrobot states rarely terminate; the others must be hit
        assert n_terminal > 0


# numpy twins of the built-in controllers, for stepping gymnasium in Python
NUMPY_CONTROLLERS = {
    "CartPole-v1": lambda o: int(o[2] + 0.5 * o[3] + 0.01 * o[0] + 0.1 * o[1] > 0),
    "MountainCar-v0": lambda o: 2 if o[1] >= 0 else 0,
    "Acrobot-v1": lambda o: 2 if o[4] < 0 else 0,
}


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_numpy_twins_are_the_builtin_controllers(name):
    spec = envs.make(name)
    pol = policies.controller(name)
    states = np.random.default_rng(1).normal(size=(500, spec.obs_dim)).astype(np.float32) * 0.5
    jax_actions = np.asarray(metrics.policy_actions(pol, jnp.asarray(states), jax.random.key(0)))
    np_actions = np.array([NUMPY_CONTROLLERS[name](s) for s in states])
    np.testing.assert_array_equal(jax_actions, np_actions)


@pytest.mark.parametrize(
    "name, n_ref", [("CartPole-v1", 20), ("MountainCar-v0", 100), ("Acrobot-v1", 100)]
)
def test_episode_returns_agree_statistically(name, n_ref):
    """A fixed controller scores the same in gymnax (batched) and gymnasium (stepped in Python)."""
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
    ours = metrics.episode_returns(name, policies.controller(name), 0, 400).returns
    se = np.sqrt(ours.var() / ours.size + ref_returns.var() / ref_returns.size)
    assert abs(ours.mean() - ref_returns.mean()) <= 4 * se + 1e-9, (ours.mean(), ref_returns.mean())
    # the step limits agree too
    assert ours.max() <= envs.make(name).max_steps


def test_gymnax_imports_without_its_renderers_libraries():
    """gailjax imports gymnax without matplotlib.pyplot or seaborn (issue 14: ~0.7 s of every
    start); a gymnax renderer still draws, and a later import of either is the real module."""
    code = """
import sys
import gailjax.envs
print(sorted(m for m in ("matplotlib.pyplot", "seaborn") if m in sys.modules))
import jax, matplotlib
matplotlib.use("Agg")
import gymnax
env, params = gymnax.make("Catch-bsuite")
_, state = env.reset(jax.random.key(0), params)
fig, _ = env.render(state, params)
import matplotlib.pyplot as plt, seaborn
print(type(fig).__name__, type(plt).__name__, type(seaborn).__name__, len(seaborn.color_palette()))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1] == "Figure module module 10"


def test_a_deferred_module_read_during_the_import_window(tmp_path, monkeypatch):
    """A stand-in whose attribute is read while it still stands in sys.modules imports the
    real module (no recursion), as it does once the window has closed."""
    from gailjax._gymnax import _deferred

    (tmp_path / "gj_probe_module.py").write_text("VALUE = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "gj_probe_module", raising=False)
    with _deferred(("gj_probe_module",)):
        import gj_probe_module as inside

        assert type(inside).__name__ == "_Deferred"
        assert inside.VALUE == 3
    assert type(sys.modules["gj_probe_module"]).__name__ == "module"
    with _deferred(("gj_probe_other",)):
        pass
    assert "gj_probe_other" not in sys.modules
