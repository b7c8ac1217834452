"""THE rollout: batched episodes of any policy, as one jitted ``vmap`` over episodes of a
``lax.scan`` over time.

Every algorithm, metric and benchmark rolls out through :func:`rollout_batch` (inside their own
``jit``) or :func:`rollout` (the checked public entry). There is no second rollout loop.

Recording convention: step ``t`` records ``obs[t] = s_t``, the observation in which ``actions[t]
= a_t`` was chosen, and the reward ``r_t`` of that transition; ``next_obs[t] = s_{t+1}`` (the true
next observation, never an auto-reset one) is derived from them. An episode ends at
``terminated or truncated``; after that, ``mask`` is False and the environment state is frozen.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import envs as envs_lib
from gailjax.checks import check_positive_int
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.policies import Policy, check_action, check_labels
from gailjax.settings import PAIRINGS as PAIRINGS


class Trajectories(NamedTuple):
    """A batch of episodes, padded to the environment's step limit ``T``."""

    obs: jax.Array  # [E, T, obs_dim] s_t: the state in which actions[:, t] was taken
    actions: jax.Array  # [E, T] int32 a_t; continuous actions: [E, T, action_dim] float32
    rewards: jax.Array  # [E, T] float32 r_t (0 where mask is False)
    terminated: jax.Array  # [E, T] bool: s_{t+1} is terminal (not a time-limit truncation)
    mask: jax.Array  # [E, T] bool: step t happened
    final_obs: jax.Array  # [E, obs_dim] the observation after each episode's last step
    returns: jax.Array  # [E] sum of rewards
    lengths: jax.Array  # [E] int32 number of steps
    env_states: Any = None  # with record_states=True: the env state pytree at each s_t, [E, T, ...]

    @property
    def next_obs(self) -> jax.Array:
        """``[E, T, obs_dim]`` s_{t+1}, the observation each action led to.

        Derived, not stored: after an episode ends its observation is frozen at the last one, so
        ``s_{t+1} = obs[t+1]`` for every valid ``t`` except the last step of a full-length
        episode, which is ``final_obs``.
        """
        return jnp.concatenate([self.obs[:, 1:], self.final_obs[:, None]], axis=1)

    @property
    def n_steps(self) -> int:
        """Number of valid (state, action) pairs in the batch."""
        return int(np.asarray(self.mask).sum())


class Dataset(NamedTuple):
    """Host-side (state, action) pairs, the valid steps of some trajectories."""

    states: np.ndarray  # [N, obs_dim] float32
    actions: np.ndarray  # [N] int32; continuous actions: [N, action_dim] float32

    def __len__(self) -> int:
        return int(self.states.shape[0])


class Start(NamedTuple):
    """Where episodes begin instead of a reset: one entry per episode."""

    obs: jax.Array  # [E, obs_dim]
    env_state: Any  # the env state pytree, leaves [E, ...]
    done: jax.Array  # [E] bool: already over (the episode records nothing)


def rollout_batch(
    env: EnvSpec,
    policy: Policy,
    key: jax.Array,
    n_episodes: int,
    start: Start | None = None,
    record_states: bool = False,
) -> Trajectories:
    """Roll ``policy`` out for ``n_episodes`` independent episodes; pure and jittable.

    ``n_episodes``, ``record_states`` and the step limit are static; ``env.params`` and
    ``policy.params`` are traced, so new tree or network parameters of the same shapes reuse
    the compiled code. ``start`` continues episodes from given states (e.g. to branch from a
    copied mid-episode state); the time limit still counts from the state's own ``time``.
    ``record_states`` also returns the environment state in which each action was taken.
    A host (gymnasium) environment cannot be stepped here: :func:`rollout` steps it.
    Long because the scanned step is a closure over the env, the policy and the start, kept
    beside the code that sets them up, so one jitted program reads in one place.
    """
    if env.on_host:
        raise GailjaxError(
            f"env: {env.name} is a gymnasium environment stepped on the host, which "
            "rollout_batch (pure, inside jit) cannot step; use gailjax.rollout(...)"
        )
    gym_env, params = env.env, env.params

    def episode(key_episode, start_obs, start_state, start_done):
        key_reset, key_steps = jax.random.split(key_episode)
        if start_obs is None:
            obs0, state0 = gym_env.reset_env(key_reset, params)
            done0 = jnp.asarray(False)
        else:
            obs0, state0, done0 = start_obs, start_state, start_done
        state0 = jax.tree.map(jnp.asarray, state0)

        def step(carry, key_t):
            obs, state, done = carry
            key_act, key_env = jax.random.split(key_t)
            action = check_action(policy.act(obs, key_act), policy.name, env.action_space)
            next_obs, next_state, reward, terminated, _ = gym_env.step_env(
                key_env, state, action, params
            )
            truncated = gym_env.is_truncated(next_state, params)
            valid = jnp.logical_not(done)
            record = (
                obs,
                action,
                jnp.where(valid, reward, 0.0),
                jnp.logical_and(valid, terminated),
                valid,
                state if record_states else None,
            )
            # Freeze the episode once it is over: no auto-reset, no drifting physics, and the
            # observation stays at the last one (which is what makes `next_obs` derivable).
            state = jax.tree.map(lambda old, new: jnp.where(done, old, new), state, next_state)
            obs = jnp.where(done, obs, next_obs)
            done = done | terminated | truncated
            return (obs, state, done), record

        carry0 = (jnp.asarray(obs0, jnp.float32), state0, done0)
        (final_obs, _, _), records = jax.lax.scan(
            step, carry0, jax.random.split(key_steps, env.max_steps)
        )
        return final_obs, records

    keys = jax.random.split(key, n_episodes)
    if start is None:
        final_obs, records = jax.vmap(lambda k: episode(k, None, None, None))(keys)
    else:
        final_obs, records = jax.vmap(episode)(keys, start.obs, start.env_state, start.done)
    obs, actions, rewards, terminated, mask, env_states = records
    return Trajectories(
        obs=obs,
        actions=actions,
        rewards=rewards,
        terminated=terminated,
        mask=mask,
        final_obs=final_obs,
        returns=rewards.sum(axis=1),
        lengths=mask.sum(axis=1).astype(jnp.int32),
        env_states=env_states,
    )


_rollout_jit = jax.jit(rollout_batch, static_argnames=("n_episodes", "record_states"))


def rollout(
    env: str | EnvSpec,
    policy: Policy,
    key: jax.Array | int,
    n_episodes: int,
    *,
    record_states: bool = False,
) -> Trajectories:
    """Checked public entry to :func:`rollout_batch` (compiled once per env/policy kind/size).

    Args:
      env: an environment name or :class:`~gailjax.envs.EnvSpec`; a gymnasium environment is
        stepped on the host (:mod:`gailjax.host`) and gives the same :class:`Trajectories`.
      policy: a :class:`~gailjax.policies.Policy`.
      key: a JAX PRNG key or an integer seed.
      n_episodes: number of independent episodes (>= 1).
    """
    env = envs_lib.make(env)
    if not isinstance(policy, Policy):
        raise GailjaxTypeError(
            f"policy: expected a gailjax Policy, got {type(policy).__name__}; wrap a function "
            "with gailjax.policies.from_function(fn) or a tree with gailjax.trees.as_policy(tree)"
        )
    n_episodes = check_positive_int(n_episodes, "n_episodes")
    if env.on_host:
        if record_states:
            raise GailjaxError(
                f"record_states: {env.name} is a gymnasium environment stepped on the host, "
                "whose states gailjax cannot copy or restore"
            )
        from gailjax import host

        traj = host.rollout(env, policy, as_key(key), n_episodes)
    else:
        traj = _rollout_jit(env, policy, as_key(key), n_episodes, record_states=record_states)
    _check_actions_in_range(traj, env, policy)
    return traj


def paired_states(traj: Trajectories, pairing: Literal["state", "next_state"] = "state"):
    """The states each action is paired with: ``s_t`` (``"state"``, correct) or ``s_{t+1}``
    (``"next_state"``, the original GAIL-DT code's shift: the state AFTER the action)."""
    if pairing == "state":
        return traj.obs
    if pairing == "next_state":
        return traj.next_obs
    raise GailjaxError(f"pairing: expected 'state' or 'next_state', got {pairing!r}")


def to_dataset(traj: Trajectories, pairing: Literal["state", "next_state"] = "state") -> Dataset:
    """The valid (state, action) pairs of ``traj`` as one host-side data set.

    ``pairing="state"`` (default, correct) gives ``(s_t, a_t)``. ``pairing="next_state"``
    reproduces the original GAIL-DT code's shifted pairs ``(s_{t+1}, a_t)``.
    """
    states = paired_states(traj, pairing)
    mask = np.asarray(traj.mask)
    return Dataset(
        states=np.asarray(states, dtype=np.float32)[mask],
        actions=np.asarray(traj.actions, dtype=_action_dtype(traj.actions))[mask],
    )


def _action_dtype(actions) -> type:
    """int32 for discrete actions ``[E, T]``, float32 for continuous ``[E, T, action_dim]``."""
    return np.float32 if np.ndim(actions) == 3 else np.int32


class PairBuffer(NamedTuple):
    """(state, action) pairs in a fixed-capacity buffer: rows ``[0, count)`` are valid.

    The jittable counterpart of :class:`Dataset`, for data sets that grow inside a loop
    without changing shape (and so without recompiling).
    """

    states: jax.Array  # [capacity, obs_dim]
    actions: jax.Array  # [capacity] int32; continuous actions: [capacity, action_dim] float32
    count: jax.Array  # int32 scalar

    @property
    def capacity(self) -> int:
        return int(self.actions.shape[0])

    @property
    def valid(self) -> jax.Array:
        return jnp.arange(self.capacity) < self.count

    def to_dataset(self) -> Dataset:
        n = int(self.count)  # sliced on the host: a device slice would compile per size
        return Dataset(
            states=np.asarray(self.states, np.float32)[:n],
            actions=np.asarray(self.actions, _buffer_action_dtype(self.actions))[:n],
        )


def _buffer_action_dtype(actions) -> type:
    """int32 for discrete actions ``[capacity]``, float32 for continuous ones."""
    return np.float32 if np.ndim(actions) == 2 else np.int32


def empty_buffer(capacity: int, obs_dim: int, action_shape=(), dtype=jnp.int32) -> PairBuffer:
    """An empty buffer of ``capacity`` rows for actions of ``action_shape`` and ``dtype`` (an
    action space's ``shape`` and ``dtype``; by default int32 indices)."""
    return PairBuffer(
        states=jnp.zeros((capacity, obs_dim), jnp.float32),
        actions=jnp.zeros((capacity, *action_shape), dtype),
        count=jnp.int32(0),
    )


def append_pairs(buffer: PairBuffer, states, actions, mask) -> PairBuffer:
    """Append the ``mask``-ed pairs (any leading shape, e.g. ``[E, T]``) in row-major order,
    i.e. episode after episode; pairs beyond the capacity are dropped. Jittable."""
    flat_mask = mask.reshape(-1)
    flat_states = states.reshape(-1, states.shape[-1])
    position = buffer.count + jnp.cumsum(flat_mask) - 1
    target = jnp.where(flat_mask, position, buffer.capacity)  # out of range: dropped
    return PairBuffer(
        states=buffer.states.at[target].set(flat_states, mode="drop"),
        actions=buffer.actions.at[target].set(
            actions.reshape((-1, *buffer.actions.shape[1:])), mode="drop"
        ),
        count=jnp.minimum(buffer.count + flat_mask.sum(), buffer.capacity).astype(jnp.int32),
    )


def initial_buffer(capacity: int, traj: Trajectories, pairing: str = "state") -> PairBuffer:
    """A buffer of ``capacity`` rows holding ``traj``'s valid pairs (:func:`paired_states`):
    one compiled program (per shape) instead of a dozen eager operations compiled one by one."""
    return _initial_buffer_jit(traj, capacity, pairing)


def _initial_buffer(traj: Trajectories, capacity: int, pairing: str) -> PairBuffer:
    actions = traj.actions  # [E, T, *action shape]
    buffer = empty_buffer(capacity, traj.obs.shape[-1], actions.shape[2:], actions.dtype)
    return append_pairs(buffer, paired_states(traj, pairing), traj.actions, traj.mask)


_initial_buffer_jit = jax.jit(_initial_buffer, static_argnums=(1, 2))


def stack_members(items):
    """Pytrees of device arrays (compiled trees, buffers, discriminator states) stacked on a
    new leading member axis ``[G, ...]``, outside ``jit`` only. Stacked with numpy on the host
    and put on the device once, because ``jnp.stack`` compiles a program per field and shape
    in every process; PRNG keys (no numpy form) are stacked with ``jnp.stack``."""

    def stack(*xs):
        if jax.dtypes.issubdtype(xs[0].dtype, jax.dtypes.prng_key):
            return jnp.stack(xs)
        return jax.device_put(np.stack([np.asarray(x) for x in xs]))

    return jax.tree.map(stack, *items)


def unstack_members(stacked) -> list:
    """The members of a ``[G, ...]`` stack (:func:`stack_members`'s inverse), one by one."""
    n = jax.tree.leaves(stacked)[0].shape[0]
    return [jax.tree.map(lambda x, m=m: x[m], stacked) for m in range(n)]


def as_key(key: jax.Array | int) -> jax.Array:
    """Accept a PRNG key or an integer seed."""
    if isinstance(key, (int, np.integer)):
        return jax.random.key(int(key))
    return key


def _check_actions_in_range(traj: Trajectories, env: EnvSpec, policy: Policy) -> None:
    space = env.action_space
    actions = np.asarray(traj.actions)[np.asarray(traj.mask)]
    check_labels(policy, actions, space=space)  # NaN or inf: no action
    outside = space.outside(actions)
    if outside.any():
        raise GailjaxError(
            f"policy {policy.name!r} chose {space.describe_outside(actions[outside][0], env.name)}"
        )
