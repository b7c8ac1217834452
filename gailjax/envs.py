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
    # "jax": a gymnax environment, rolled out inside jit; "host": a gymnasium environment
    # stepped on the host (gailjax.host), ``env`` its HostEnv and ``params`` None
    backend: str = struct.field(pytree_node=False, default="jax")

    @property
    def on_host(self) -> bool:
        """Whether episodes are stepped on the host (a gymnasium environment)."""
        return self.backend == "host"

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
    # gymnasium's (stepped on the host)
    "LunarLander-v3": (
        (
            "x",
            "y",
            "vx",
            "vy",
            "angle",
            "angular velocity",
            "left leg contact",
            "right leg contact",
        ),
        ("do nothing", "fire left", "fire main", "fire right"),
    ),
}
# prefixes that force a backend: "gymnax:ID" (JAX-native), "gymnasium:ID" (stepped on the host,
# also for an id that is JAX-native here)
GYMNAX_PREFIX, GYMNASIUM_PREFIX = "gymnax:", "gymnasium:"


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


class Flattened(gymnax.environments.environment.Environment):
    """A gymnax environment whose observations (a grid, an image, a scalar) are flattened to
    one float32 vector, row-major: feature ``x{i}`` is element ``i`` of ``obs.reshape(-1)``."""

    def __init__(self, inner):
        self.inner = inner

    @property
    def name(self) -> str:
        return getattr(self.inner, "name", type(self.inner).__name__)

    @property
    def default_params(self):
        return self.inner.default_params

    @property
    def num_actions(self) -> int:
        return self.inner.num_actions

    def reset_env(self, key, params):
        obs, state = self.inner.reset_env(key, params)
        return _flat(obs), state

    def step_env(self, key, state, action, params):
        obs, state, reward, done, info = self.inner.step_env(key, state, action, params)
        return _flat(obs), state, reward, done, info

    def is_truncated(self, state, params):
        return self.inner.is_truncated(state, params)

    def action_space(self, params=None):
        return self.inner.action_space(params)

    def observation_space(self, params):
        space = self.inner.observation_space(params)
        shape = tuple(space.shape)
        size = int(np.prod(shape))
        low = np.broadcast_to(np.asarray(space.low, np.float32), shape).reshape(size)
        high = np.broadcast_to(np.asarray(space.high, np.float32), shape).reshape(size)
        return gymnax.environments.spaces.Box(low, high, (size,), jnp.float32)

    def __repr__(self) -> str:
        return f"Flattened({self.inner})"


def _flat(obs):
    return jnp.asarray(obs, jnp.float32).reshape(-1)


@functools.cache
def _gymnax_env(name: str):
    # One instance per name: the instance is hashed into compiled functions, so reusing it
    # means two `make("CartPole-v1")` calls share compiled rollouts.
    if name == "MountainCarContinuous-v0":
        env = ContinuousMountainCar()
        return env, env.default_params
    try:
        env, params = gymnax.make(name)
    except Exception as err:  # gymnax's own failure (MNISTBandit downloads its data)
        raise GailjaxError(
            f"env: gymnax could not make {name!r} ({type(err).__name__}: {err}); "
            "choose another environment"
        ) from None
    return _flattened(env, params), params


def _flattened(env, params):
    """``env`` as is when its observations are float vectors, else :class:`Flattened`; a
    refusal for observations that are not one array of numbers."""
    obs, _ = jax.eval_shape(env.reset_env, jax.random.key(0), params)
    if not hasattr(obs, "shape") or not hasattr(obs, "dtype"):
        raise GailjaxError(
            f"env: {getattr(env, 'name', env)} gives {type(obs).__name__} observations; "
            "gailjax needs one array of numbers (flattened to a vector)"
        )
    if not (jnp.issubdtype(obs.dtype, jnp.number) or obs.dtype == jnp.bool_):
        raise GailjaxError(
            f"env: {getattr(env, 'name', env)} gives observations of dtype {obs.dtype}; "
            "gailjax needs numbers"
        )
    if len(obs.shape) == 1 and obs.dtype == jnp.float32:
        return env
    return Flattened(env)


def _names(obs_dim, space, name, feature_names, action_names, known) -> tuple[tuple, tuple]:
    """The feature and action names of either backend's env: given, else the table's (``known``),
    else generic; checked against its widths."""
    known_features, known_actions = known
    features = tuple(feature_names or known_features or (f"x{i}" for i in range(obs_dim)))
    actions = tuple(action_names or known_actions or space.default_names())
    if len(features) != obs_dim:
        raise GailjaxError(
            f"feature_names: {len(features)} names given but {name} observations have "
            f"{obs_dim} features"
        )
    space.check_width(len(actions), name)
    return features, actions


def _host_spec(host_env, obs_dim, space, name, feature_names, action_names, known) -> EnvSpec:
    features, actions = _names(obs_dim, space, name, feature_names, action_names, known)
    return EnvSpec(
        params=None,
        env=host_env,
        name=name,
        feature_names=features,
        action_space=space.with_names(actions),
        max_steps=host_env.max_steps,
        backend="host",
    )


def _known_env_message(env: str) -> str:
    return (
        f"env: unknown environment {env!r}; known: {', '.join(ALL_ENV_NAMES)}, any gymnax id "
        f"(gymnax.registered_envs, or 'gymnax:ID'), any registered gymnasium id "
        f"('gymnasium:ID' to step it on the host), or a gymnax or gymnasium Env instance"
    )


def bare_id(name: str) -> str:
    """An environment name without its backend prefix (``gymnasium:CartPole-v1`` ->
    ``CartPole-v1``): the dynamics, and so the experts, are the same."""
    for prefix in (GYMNAX_PREFIX, GYMNASIUM_PREFIX):
        if name.startswith(prefix):
            return name[len(prefix) :]
    return name


def resolve(env: str) -> tuple[str, str]:
    """``(backend, id)`` of an environment name: a prefix forces one; a JAX-native name (the
    registry's or gymnax's) stays JAX-native; any other id gymnasium knows is stepped on the
    host. Unknown: a one-line refusal."""
    if env.startswith(GYMNAX_PREFIX):
        bare = env[len(GYMNAX_PREFIX) :]
        if bare not in _KNOWN_JAX and bare not in gymnax.registered_envs:
            raise GailjaxError(
                f"env: gymnax has no environment {bare!r}; its ids are "
                f"{', '.join(gymnax.registered_envs)}"
            )
        return "jax", bare
    bare = env[len(GYMNASIUM_PREFIX) :] if env.startswith(GYMNASIUM_PREFIX) else env
    if ":" in bare:  # gymnasium would import the module named before the colon
        raise GailjaxError(
            f"env: {env!r} names a module to import; gailjax imports no module named in an "
            "environment id (a results file holds one): import the module that registers "
            "the environment yourself, then pass its id"
        )
    if env.startswith(GYMNASIUM_PREFIX):
        return "host", bare
    if env in _KNOWN_JAX or env in gymnax.registered_envs:
        return "jax", env
    from gailjax import host

    if host.registered(env):
        return "host", env
    raise GailjaxError(_known_env_message(env))


_KNOWN_JAX = frozenset(ALL_ENV_NAMES)


def make(
    env: str | EnvSpec | Any,
    params: Any = None,
    *,
    feature_names: tuple[str, ...] | list[str] | None = None,
    action_names: tuple[str, ...] | list[str] | None = None,
    max_steps: int | None = None,
) -> EnvSpec:
    """Return the :class:`EnvSpec` for ``env``.

    Args:
      env: a name: one of :data:`ALL_ENV_NAMES`, any gymnax id (``"Catch-bsuite"``), any
        registered gymnasium id (``"LunarLander-v3"``: stepped on the host, see
        :mod:`gailjax.host`); ``"gymnax:ID"`` and ``"gymnasium:ID"`` force a backend
        (``"gymnasium:CartPole-v1"``). Or an existing :class:`EnvSpec` (returned as is), a gymnax
        ``Environment`` instance of your own, or a ``gymnasium.Env`` instance (or a function
        that makes one), stepped on the host.
      params: a gymnax environment's parameters; defaults to ``env.default_params``.
      feature_names, action_names: readable names; default to the registry's for known
        environments and to ``x0, x1, ...`` / ``action 0, ...`` otherwise.
      max_steps: a gymnasium environment without a time limit: its episodes' step limit.
    """
    if isinstance(env, EnvSpec):
        return env
    if isinstance(env, str):
        backend, bare = resolve(env)
        _check_backend_arguments(env, backend, params, max_steps)
        known = _KNOWN.get(bare, (None, None))
        if backend == "host":
            from gailjax import host

            host_env, obs_dim, space = host.from_id(bare)
            name = bare if not (bare in _KNOWN_JAX or bare in gymnax.registered_envs) else env
            return _host_spec(host_env, obs_dim, space, name, feature_names, action_names, known)
        gym_env, default_params = _gymnax_env(bare)
        known_features, known_actions = known
        name = bare
    elif hasattr(env, "step_env") and hasattr(env, "reset_env"):
        _check_backend_arguments(getattr(env, "name", env), "jax", params, max_steps)
        default_params = env.default_params
        gym_env = _flattened(env, default_params if params is None else params)
        name = getattr(env, "name", type(env).__name__)
        known_features, known_actions = _KNOWN.get(name, (None, None))
    elif _is_gymnasium_env(env):
        from gailjax import host

        _check_backend_arguments(env, "host", params, None)
        host_env, obs_dim, space = host.from_instance(env, max_steps)
        return _host_spec(
            host_env,
            obs_dim,
            space,
            host_env.name,
            feature_names,
            action_names,
            _KNOWN.get(host_env.name, (None, None)),
        )
    else:
        raise GailjaxTypeError(
            f"env: expected an environment name ({', '.join(ENV_NAMES)}, a gymnax or gymnasium "
            f"id), an EnvSpec, a gymnax Environment or a gymnasium.Env, got {type(env).__name__}"
        )
    params = default_params if params is None else params

    obs_dim = _observation_size(gym_env, params)
    space = _action_space(gym_env, params)
    features, actions = _names(
        obs_dim, space, name, feature_names, action_names, (known_features, known_actions)
    )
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


def _check_backend_arguments(env, backend: str, params, max_steps) -> None:
    """``params`` are a gymnax environment's, ``max_steps`` a gymnasium one's."""
    if backend == "host" and params is not None:
        raise GailjaxError(
            f"params: {env} is a gymnasium environment, which takes no gymnax params "
            "(configure it with gymnasium.make's keywords and pass the instance)"
        )
    if backend == "jax" and max_steps is not None:
        raise GailjaxError(
            f"max_steps: {env} is a gymnax environment, whose step limit is "
            "params.max_steps_in_episode (pass params=...)"
        )


def _is_gymnasium_env(env) -> bool:
    try:
        import gymnasium
    except ImportError:  # pragma: no cover
        return False
    return isinstance(env, gymnasium.Env) or (callable(env) and not isinstance(env, type))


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
