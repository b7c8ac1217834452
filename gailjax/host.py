"""The second environment backend: gymnasium environments stepped on the host.

A gymnasium environment cannot run inside ``jit``, so its episodes are stepped in Python: a
``gymnasium.vector`` environment of one copy per episode, and the policy (a tree, an expert, a
mixture) called once per step for the whole batch as ONE jitted call. What comes back is the
same :class:`~gailjax.rollout.Trajectories` the JAX rollout returns, recorded by the same
convention: ``obs[t]`` is the observation ``actions[t]`` was chosen in, an episode is frozen
after ``terminated or truncated`` (mask False, observation held at the last one), padded to the
step limit.

Seeds. Each episode's key is split as the JAX rollout splits it, into a reset key and a steps
key; the reset key gives the integer seed of the episode's ``reset(seed=...)`` (32 random bits
of it), and step ``t``'s action key is ``fold_in(steps key, t)``. So the protocol's key streams
(:mod:`gailjax.protocol`) give training, selection, evaluation and test-set episodes their own
start states here too, and the same key gives the same episodes.

What a host environment cannot do: restore a saved state, or step inside ``jit``. AggreVaTe's
branch rollouts, the refinement's batched rollouts inside ``jit``, expert training and the
sweep need the JAX backend and refuse a host environment with the reason
(:func:`require_jax`). GAIL runs: its episodes are stepped here and handed to its jitted
steps (``gailjax.algorithms.gail``).

Vector environments: ``SyncVectorEnv`` (every copy in this process). Measured against
``AsyncVectorEnv`` (one process per copy) by ``benchmarks/host_vector.py`` on the 2-core CPU,
the synchronous one was 3-23x faster for CartPole-v1 and LunarLander-v3 at 16 and 100 copies
(2026-12-22): a step of these environments costs microseconds, less than sending it to another
process, and 100 processes share 2 cores.
"""

from __future__ import annotations

import atexit
import copy
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import spaces
from gailjax.errors import GailjaxError

BOX2D_FIX = 'pip install "gailjax[box2d]"'
VECTOR_MODES = ("sync", "async")


def _gymnasium():
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium comes with gymnax
        raise GailjaxError(
            "env: gymnasium environments need gymnasium: pip install gymnasium"
        ) from None
    return gymnasium


class HostEnv:
    """A gymnasium environment gailjax steps on the host: how to make a copy of it, its spaces
    and step limit, and its vector environments (one per batch size, made once and reused).

    Hashed by identity (it is a static part of compiled functions): ``make`` returns one
    instance per registered id.
    """

    def __init__(self, factory: Callable[[], Any], name: str, probe, max_steps: int, vector="sync"):
        if vector not in VECTOR_MODES:
            raise GailjaxError(f"vector: expected one of {VECTOR_MODES}, got {vector!r}")
        self.factory = factory
        self.name = name
        self.max_steps = int(max_steps)
        self.vector_mode = vector
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self._vectors: dict[int, Any] = {}

    def __repr__(self) -> str:
        return f"HostEnv({self.name!r})"

    def observation_space(self, params=None):
        """The observation space (gymnax's signature, for the report's plots)."""
        del params
        return self.single_observation_space

    def vector(self, n: int):
        """A vector environment of ``n`` copies, made on first use and kept."""
        if n not in self._vectors:
            gymnasium = _gymnasium()
            fns = [self.factory] * n
            kwargs = {"autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}
            if self.vector_mode == "async":
                vec = gymnasium.vector.AsyncVectorEnv(fns, **kwargs)
            else:
                vec = gymnasium.vector.SyncVectorEnv(fns, **kwargs)
            self._vectors[n] = vec
        return self._vectors[n]

    def close(self) -> None:
        for vec in self._vectors.values():
            vec.close()
        self._vectors.clear()


_OPEN: list[HostEnv] = []


@atexit.register
def _close_all() -> None:  # async vector envs own processes
    for env in _OPEN:
        env.close()


def _flat_box_observations(space, name: str) -> int:
    gymnasium = _gymnasium()
    box = gymnasium.spaces.Box
    if not isinstance(space, box):
        raise GailjaxError(
            f"env: {name} has {type(space).__name__} observations; gailjax needs a flat Box "
            "of numbers (wrap it in gymnasium.wrappers.FlattenObservation)"
        )
    if len(space.shape) != 1:
        raise GailjaxError(
            f"env: {name} has observations of shape {space.shape} (an image or grid); gailjax "
            "needs a flat Box (wrap it in gymnasium.wrappers.FlattenObservation)"
        )
    return int(space.shape[0])


def _action_space(space, name: str) -> spaces.ActionSpace:
    gymnasium = _gymnasium()
    if isinstance(space, gymnasium.spaces.Discrete):
        if int(space.start) != 0:
            raise GailjaxError(
                f"env: {name} numbers its actions from {int(space.start)}; gailjax needs "
                "Discrete(n) from 0 (wrap the env to shift its actions)"
            )
        return spaces.Discrete(int(space.n))
    if isinstance(space, gymnasium.spaces.Box):
        try:
            return spaces.from_gymnax(space)
        except GailjaxError as err:
            raise GailjaxError(f"{err} ({name})") from None
    raise GailjaxError(
        f"env: {name} has a {type(space).__name__} action space; gailjax needs Discrete or Box"
    )


def _make_or_explain(env_id: str, **kwargs):
    gymnasium = _gymnasium()
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.DependencyNotInstalled as err:
        if "box2d" in str(err).lower():
            raise GailjaxError(
                f"env: {env_id} needs Box2D, which is not installed: {BOX2D_FIX}"
            ) from None
        raise GailjaxError(f"env: {env_id} needs a package that is missing: {err}") from None


def registered(env_id: str) -> bool:
    """Whether gymnasium knows ``env_id``."""
    gymnasium = _gymnasium()
    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error:
        return False
    return True


@functools.cache
def from_id(env_id: str, vector: str = "sync") -> tuple[HostEnv, int, spaces.ActionSpace]:
    """The :class:`HostEnv` of a registered gymnasium id, its observation width and action
    space; one per id (so two ``make`` calls share compiled step functions)."""
    if not registered(env_id):
        raise GailjaxError(
            f"env: gymnasium has no environment {env_id!r}; register it first "
            "(gymnasium.register) or check the id (gymnasium.pprint_registry())"
        )
    probe = _make_or_explain(env_id)
    try:
        limit = probe.spec.max_episode_steps if probe.spec is not None else None
        if not limit:
            raise GailjaxError(
                f"env: {env_id} has no step limit (max_episode_steps); register it with one"
            )
        host = HostEnv(functools.partial(_make_or_explain, env_id), env_id, probe, limit, vector)
        return host, *_spaces(host, env_id)
    finally:
        probe.close()


def from_instance(env, max_steps: int | None, vector: str = "sync"):
    """A :class:`HostEnv` of a user's ``gymnasium.Env`` instance: its copies are deep copies of
    it (a factory, ``lambda: make_my_env()``, works too)."""
    gymnasium = _gymnasium()
    if isinstance(env, gymnasium.Env):
        name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        template = env

        def factory():
            return copy.deepcopy(template)

        probe = env
    else:  # a factory
        factory = env
        probe = env()
        if not isinstance(probe, gymnasium.Env):
            raise GailjaxError(
                f"env: the factory {env!r} returned {type(probe).__name__}, not a gymnasium.Env"
            )
        name = probe.spec.id if probe.spec is not None else type(probe.unwrapped).__name__
    limit = max_steps or (probe.spec.max_episode_steps if probe.spec is not None else None)
    if not limit or int(limit) < 1:
        raise GailjaxError(
            f"env: {name} has no step limit; pass max_steps=N to gailjax.make (or wrap it in "
            "gymnasium.wrappers.TimeLimit)"
        )
    host = HostEnv(factory, name, probe, int(limit), vector)
    return host, *_spaces(host, name)


def _spaces(host: HostEnv, name: str):
    obs_dim = _flat_box_observations(host.single_observation_space, name)
    space = _action_space(host.single_action_space, name)
    _OPEN.append(host)
    return obs_dim, space


# --- the host rollout -----------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("n",))
def _episode_keys(key, n: int):
    """Each episode's reset seed (32 bits of its reset key) and steps key, split as the JAX
    rollout splits its episode keys."""

    def one(key_episode):
        key_reset, key_steps = jax.random.split(key_episode)
        return jax.random.bits(key_reset, dtype=jnp.uint32), key_steps

    return jax.vmap(one)(jax.random.split(key, n))


@functools.partial(jax.jit, static_argnames=("space",))
def _act(policy, obs, keys_steps, t, space):
    """Every episode's action at step ``t``: ONE jitted call for the batch."""
    from gailjax.policies import check_action

    def one(o, key_steps):
        action = policy.act(o, jax.random.fold_in(key_steps, t))
        return check_action(action, policy.name, space)

    return jax.vmap(one)(obs, keys_steps)


def reset_seeds(key, n_episodes: int) -> np.ndarray:
    """The integer reset seeds of the ``n_episodes`` episodes of ``key``."""
    seeds, _ = _episode_keys(key, n_episodes)
    return np.asarray(seeds).astype(np.int64)


def reset_observations(env, key, n: int) -> np.ndarray:
    """The first observations ``[n, obs_dim]`` of the ``n`` episodes of ``key``."""
    obs, _ = env.env.vector(n).reset(seed=[int(s) for s in reset_seeds(key, n)])
    return np.asarray(obs, np.float32).reshape(n, env.obs_dim)


def rollout(env, policy, key, n_episodes: int):
    """``n_episodes`` episodes of ``policy`` in the host environment of ``env`` (an
    :class:`~gailjax.envs.EnvSpec` whose backend is ``"host"``), as
    :class:`~gailjax.rollout.Trajectories`."""
    from gailjax.rollout import Trajectories

    host: HostEnv = env.env
    space = env.action_space
    n, steps = int(n_episodes), env.max_steps
    seeds, keys_steps = _episode_keys(key, n)
    vec = host.vector(n)
    obs, _ = vec.reset(seed=[int(s) for s in np.asarray(seeds)])
    obs = np.asarray(obs, np.float32).reshape(n, env.obs_dim)
    obs_rec = np.zeros((n, steps, env.obs_dim), np.float32)
    act_rec = np.zeros((n, steps, *space.shape), space.dtype)
    rewards = np.zeros((n, steps), np.float32)
    terminated = np.zeros((n, steps), bool)
    mask = np.zeros((n, steps), bool)
    done = np.zeros(n, bool)
    for t in range(steps):
        if done.all():  # the rest stays padded: frozen observations, no valid step
            obs_rec[:, t:] = obs[:, None]
            break
        action = np.asarray(_act(policy, obs, keys_steps, t, space))
        valid = ~done
        obs_rec[:, t], act_rec[:, t], mask[:, t] = obs, action, valid
        next_obs, reward, term, trunc, _ = vec.step(action)
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
        rewards[:, t] = np.where(valid, np.asarray(reward, np.float32), 0.0)
        terminated[:, t] = valid & term
        # frozen after the end: a done copy's next step is gymnasium's auto-reset, ignored here
        obs = np.where(done[:, None], obs, np.asarray(next_obs, np.float32).reshape(n, -1))
        done = done | term | trunc
    return Trajectories(
        obs=jnp.asarray(obs_rec),
        actions=jnp.asarray(act_rec),
        rewards=jnp.asarray(rewards),
        terminated=jnp.asarray(terminated),
        mask=jnp.asarray(mask),
        final_obs=jnp.asarray(obs),
        returns=jnp.asarray(rewards.sum(axis=1)),
        lengths=jnp.asarray(mask.sum(axis=1).astype(np.int32)),
        env_states=None,
    )


# why each of these steps only JAX-native environments (their refusals of a host one)
JAX_ONLY = {
    "aggrevate": "AggreVaTe branches rollouts from visited states, which needs to copy and "
    "restore an environment's state (a gymnasium environment cannot)",
    "refine": "the refinement rolls stacks of trees out inside one jitted program, which steps "
    "only JAX-native environments",
}
EXTRACT_ON_HOST = "extract with bc, dagger or viper, or use a JAX-native (gymnax) environment"


def require_jax(env, what: str, reason: str, fix: str = EXTRACT_ON_HOST) -> None:
    """Refuse a host (gymnasium) environment for ``what``, saying why and what works."""
    if env.on_host:
        raise GailjaxError(
            f"{what}: {env.name} is a gymnasium environment stepped on the host, and {reason}; "
            f"{fix}"
        )
