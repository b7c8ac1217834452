"""Environment registry: a name (or a user's gymnax environment) -> an :class:`EnvSpec`.

An :class:`EnvSpec` bundles a gymnax environment with its parameters and the human-readable
names of its observation features and actions. Every report, rule text and plot takes its
names from here, so they are written once.

Two action kinds share the one spec: discrete (``n_actions`` named actions, an action is an
int32 index) and continuous (a box ``[action_low, action_high]`` of ``action_dim`` named
dimensions, an action is a float32 vector ``[action_dim]``). :data:`ENV_NAMES` are the
discrete environments (as before), :data:`CONTINUOUS_ENV_NAMES` the continuous ones and
:data:`ALL_ENV_NAMES` both.

gymnax's ``MountainCarContinuous-v0`` differs from gymnasium's in one line (it zeroes a
negative velocity at the goal instead of at the left wall, so it also ends episodes that
gymnasium does not); the registry's environment is :class:`ContinuousMountainCar`, gymnax's
with that line as gymnasium has it (see the parity tests).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from gailjax._gymnax import continuous_mountain_car, gymnax
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.settings import ALL_ENV_NAMES as ALL_ENV_NAMES
from gailjax.settings import CONTINUOUS_ENV_NAMES as CONTINUOUS_ENV_NAMES
from gailjax.settings import ENV_NAMES


@struct.dataclass
class EnvSpec:
    """A gymnax environment with its parameters and readable names.

    ``env`` and the names are static (hashed into compiled functions); ``params`` is traced, so
    changing a physical constant does not recompile a rollout.
    """

    params: Any
    env: Any = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False)
    feature_names: tuple[str, ...] = struct.field(pytree_node=False)
    action_names: tuple[str, ...] = struct.field(pytree_node=False)
    max_steps: int = struct.field(pytree_node=False)
    # continuous actions: the box bounds, one per action dimension (None: discrete actions)
    action_low: tuple[float, ...] | None = struct.field(pytree_node=False, default=None)
    action_high: tuple[float, ...] | None = struct.field(pytree_node=False, default=None)

    @property
    def obs_dim(self) -> int:
        return len(self.feature_names)

    @property
    def continuous(self) -> bool:
        """True for a box of continuous actions, False for discrete actions."""
        return self.action_low is not None

    @property
    def n_actions(self) -> int:
        """Discrete: the number of actions. Continuous: the number of action dimensions."""
        return len(self.action_names)

    @property
    def action_dim(self) -> int:
        """Continuous: the number of action dimensions (1 for discrete: one index)."""
        return len(self.action_names) if self.continuous else 1

    @property
    def action_range(self) -> np.ndarray:
        """Continuous: ``action_high - action_low`` per dimension, float64."""
        if not self.continuous:
            raise GailjaxError(f"env: {self.name} has discrete actions, no action range")
        return np.asarray(self.action_high, np.float64) - np.asarray(self.action_low, np.float64)


# name -> (feature names, action names). Units are in the names so that thresholds read well.
_KNOWN: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "CartPole-v1": (
        ("cart position", "cart velocity", "pole angle", "pole angular velocity"),
        ("push left", "push right"),
    ),
    "MountainCar-v0": (
        ("car position", "car velocity"),
        ("accelerate left", "don't accelerate", "accelerate right"),
    ),
    "Acrobot-v1": (
        (
            "cos(joint 1 angle)",
            "sin(joint 1 angle)",
            "cos(joint 2 angle)",
            "sin(joint 2 angle)",
            "joint 1 angular velocity",
            "joint 2 angular velocity",
        ),
        ("torque -1", "torque 0", "torque +1"),
    ),
    # continuous: one name per action dimension
    "Pendulum-v1": (("cos(angle)", "sin(angle)", "angular velocity"), ("torque",)),
    "MountainCarContinuous-v0": (("car position", "car velocity"), ("force",)),
}


class ContinuousMountainCar(continuous_mountain_car.ContinuousMountainCar):
    """gymnax's MountainCarContinuous-v0 with gymnasium's wall: a car that hits the left wall
    (``position == min_position``) with negative velocity stops there. gymnax 1.0.1 instead
    zeroes a negative velocity at ``position >= goal_position``, which also ends episodes
    gymnasium continues."""

    def step_env(self, key, state, action, params):
        force = jnp.clip(action, params.min_action, params.max_action)
        velocity = (
            state.velocity + force * params.power - jnp.cos(3 * state.position) * (params.gravity)
        )
        velocity = jnp.clip(velocity, -params.max_speed, params.max_speed)
        position = jnp.clip(state.position + velocity, params.min_position, params.max_position)
        velocity = jnp.where((position == params.min_position) & (velocity < 0), 0.0, velocity)
        at_goal = (position >= params.goal_position) & (velocity >= params.goal_velocity)
        # gymnasium's reward: the action's cost is on the action as given, not the clipped force
        reward = (-0.1 * action**2 + 100.0 * at_goal).squeeze()
        state = continuous_mountain_car.EnvState(
            position=position.squeeze(), velocity=velocity.squeeze(), time=state.time + 1
        )
        done = self.is_terminal(state, params)
        obs = self.get_obs(state)
        return obs, state, reward, done, {"discount": self.discount(state, params)}


@functools.cache
def _gymnax_env(name: str):
    # One instance per name: the instance is hashed into compiled functions, so reusing it
    # means two `make("CartPole-v1")` calls share compiled rollouts.
    if name == "MountainCarContinuous-v0":
        env = ContinuousMountainCar()
        return env, env.default_params
    env, params = gymnax.make(name)
    return env, params


def make(
    env: str | EnvSpec | Any,
    params: Any = None,
    *,
    feature_names: tuple[str, ...] | list[str] | None = None,
    action_names: tuple[str, ...] | list[str] | None = None,
) -> EnvSpec:
    """Return the :class:`EnvSpec` for ``env``.

    Args:
      env: one of :data:`ENV_NAMES`, an existing :class:`EnvSpec` (returned as is), or a gymnax
        ``Environment`` instance of your own.
      params: the environment's parameters; defaults to ``env.default_params``.
      feature_names, action_names: readable names; default to the registry's for known
        environments and to ``x0, x1, ...`` / ``action 0, ...`` for your own.
    """
    if isinstance(env, EnvSpec):
        return env
    if isinstance(env, str):
        if env not in _KNOWN:
            raise GailjaxError(
                f"env: unknown environment {env!r}; known environments are "
                f"{', '.join(ENV_NAMES)} (or pass a gymnax Environment instance)"
            )
        gym_env, default_params = _gymnax_env(env)
        known_features, known_actions = _KNOWN[env]
        name = env
    elif hasattr(env, "step_env") and hasattr(env, "reset_env"):
        gym_env, default_params = env, env.default_params
        name = getattr(env, "name", type(env).__name__)
        known_features, known_actions = _KNOWN.get(name, (None, None))
    else:
        raise GailjaxTypeError(
            f"env: expected an environment name ({', '.join(ENV_NAMES)}), an EnvSpec or a gymnax "
            f"Environment, got {type(env).__name__}"
        )
    params = default_params if params is None else params

    obs_dim = _observation_size(gym_env, params)
    bounds = _action_bounds(gym_env, params)
    n_actions = len(bounds[0]) if bounds else _action_count(gym_env, params)
    features = tuple(feature_names or known_features or (f"x{i}" for i in range(obs_dim)))
    default_actions = (f"{'action' if bounds is None else 'a'} {i}" for i in range(n_actions))
    actions = tuple(action_names or known_actions or default_actions)
    if len(features) != obs_dim:
        raise GailjaxError(
            f"feature_names: {len(features)} names given but {name} observations have "
            f"{obs_dim} features"
        )
    if len(actions) != n_actions:
        raise GailjaxError(
            f"action_names: {len(actions)} names given but {name} has {n_actions} "
            f"{'actions' if bounds is None else 'action dimensions'}"
        )
    max_steps = int(params.max_steps_in_episode)
    if max_steps < 1:
        raise GailjaxError(f"params.max_steps_in_episode must be >= 1, got {max_steps}")
    return EnvSpec(
        params=params,
        env=gym_env,
        name=name,
        feature_names=features,
        action_names=actions,
        max_steps=max_steps,
        action_low=None if bounds is None else bounds[0],
        action_high=None if bounds is None else bounds[1],
    )


def _observation_size(env, params) -> int:
    obs, _ = jax.eval_shape(env.reset_env, jax.random.key(0), params)
    if len(obs.shape) != 1:
        raise GailjaxError(
            f"env: gailjax needs flat (vector) observations, {env} gives shape {obs.shape}"
        )
    return int(obs.shape[0])


def _action_count(env, params) -> int:
    space = env.action_space(params)
    n = getattr(space, "n", None)
    if n is None:
        raise GailjaxError(
            f"env: gailjax needs a discrete or box action space, {env} has {type(space).__name__}"
        )
    return int(np.asarray(n))


def _action_bounds(env, params) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """A box action space's ``(low, high)`` per dimension; None for a discrete one."""
    space = env.action_space(params)
    if getattr(space, "n", None) is not None or not hasattr(space, "low"):
        return None
    shape = tuple(space.shape)
    if len(shape) != 1:
        raise GailjaxError(
            f"env: gailjax needs a flat (vector) box of actions, {env} has shape {shape}"
        )
    low = np.broadcast_to(np.asarray(space.low, np.float64), shape)
    high = np.broadcast_to(np.asarray(space.high, np.float64), shape)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise GailjaxError(
            f"env: gailjax needs finite action bounds low < high, {env} has {low} .. {high}"
        )
    return tuple(float(v) for v in low), tuple(float(v) for v in high)
