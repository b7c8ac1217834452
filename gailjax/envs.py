"""Environment registry: a name (or a user's gymnax environment) -> an :class:`EnvSpec`.

An :class:`EnvSpec` bundles a gymnax environment with its parameters and the human-readable
names of its observation features and actions. Every report, rule text and plot takes its
names from here, so they are written once.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnax
import jax
import numpy as np
from flax import struct

from gailjax.errors import GailjaxError, GailjaxTypeError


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

    @property
    def obs_dim(self) -> int:
        return len(self.feature_names)

    @property
    def n_actions(self) -> int:
        return len(self.action_names)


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
}

ENV_NAMES: tuple[str, ...] = tuple(_KNOWN)


@functools.cache
def _gymnax_env(name: str):
    # One instance per name: the instance is hashed into compiled functions, so reusing it
    # means two `make("CartPole-v1")` calls share compiled rollouts.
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
    n_actions = _action_count(gym_env, params)
    features = tuple(feature_names or known_features or (f"x{i}" for i in range(obs_dim)))
    actions = tuple(action_names or known_actions or (f"action {i}" for i in range(n_actions)))
    if len(features) != obs_dim:
        raise GailjaxError(
            f"feature_names: {len(features)} names given but {name} observations have "
            f"{obs_dim} features"
        )
    if len(actions) != n_actions:
        raise GailjaxError(
            f"action_names: {len(actions)} names given but {name} has {n_actions} actions"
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
            f"env: gailjax needs a discrete action space, {env} has {type(space).__name__}"
        )
    return int(np.asarray(n))
