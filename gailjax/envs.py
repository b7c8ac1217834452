"""Environment registry: a name (or a user's gymnax environment) -> an :class:`EnvSpec`.

An :class:`EnvSpec` bundles a gymnax environment with its parameters and the human-readable
names of its observation features and actions. Every report, rule text and plot takes its
names from here, so they are written once.

The spec's ``action_space`` is a :class:`~gailjax.spaces.Discrete` (named actions, an action is
an int32 index) or a :class:`~gailjax.spaces.Box` (named dimensions in ``[low, high]``, an action
is a float32 vector); the space owns what differs between the two. :data:`ENV_NAMES` are the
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

from gailjax import spaces
from gailjax._gymnax import continuous_mountain_car, gymnax
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.settings import ALL_ENV_NAMES as ALL_ENV_NAMES
from gailjax.settings import CONTINUOUS_ENV_NAMES as CONTINUOUS_ENV_NAMES
from gailjax.settings import ENV_NAMES


@struct.dataclass
class EnvSpec(spaces.ReadsItsSpace):
    """A gymnax environment with its parameters, readable names and action space.

    ``env``, the names and ``action_space`` are static (hashed into compiled functions);
    ``params`` is traced, so changing a physical constant does not recompile a rollout. What
    differs between discrete and continuous actions is the space's to say
    (:mod:`gailjax.spaces`); the properties below read it.
    """

    params: Any
    env: Any = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False)
    feature_names: tuple[str, ...] = struct.field(pytree_node=False)
    action_space: spaces.ActionSpace = struct.field(pytree_node=False)
    max_steps: int = struct.field(pytree_node=False)

    @property
    def obs_dim(self) -> int:
        return len(self.feature_names)

    @property
    def action_names(self) -> tuple[str, ...]:
        return self.action_space.names

    @property
    def continuous(self) -> bool:
        """True for a box of continuous actions (for reading and printing; code that acts on
        the difference asks :attr:`action_space`)."""
        return isinstance(self.action_space, spaces.Box)

    @property
    def action_range(self) -> np.ndarray:
        """Continuous: ``action_high - action_low`` per dimension, float64."""
        if not isinstance(self.action_space, spaces.Box):
            raise GailjaxError(f"env: {self.name} has discrete actions, no action range")
        return self.action_space.range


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
    space = _action_space(gym_env, params)
    features = tuple(feature_names or known_features or (f"x{i}" for i in range(obs_dim)))
    actions = tuple(action_names or known_actions or space.default_names())
    if len(features) != obs_dim:
        raise GailjaxError(
            f"feature_names: {len(features)} names given but {name} observations have "
            f"{obs_dim} features"
        )
    space.check_width(len(actions), name)
    max_steps = int(params.max_steps_in_episode)
    if max_steps < 1:
        raise GailjaxError(f"params.max_steps_in_episode must be >= 1, got {max_steps}")
    return EnvSpec(
        params=params,
        env=gym_env,
        name=name,
        feature_names=features,
        action_space=space.with_names(actions),
        max_steps=max_steps,
    )


def _observation_size(env, params) -> int:
    obs, _ = jax.eval_shape(env.reset_env, jax.random.key(0), params)
    if len(obs.shape) != 1:
        raise GailjaxError(
            f"env: gailjax needs flat (vector) observations, {env} gives shape {obs.shape}"
        )
    return int(obs.shape[0])


def _action_space(env, params) -> spaces.ActionSpace:
    """The environment's action space as a :mod:`gailjax.spaces` space, or a clear refusal."""
    try:
        return spaces.from_gymnax(env.action_space(params))
    except GailjaxError as err:
        raise GailjaxError(f"{err} ({env})") from None
