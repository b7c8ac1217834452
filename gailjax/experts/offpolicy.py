"""What gailjax's off-policy trainers (double DQN, TD3) share: the replay buffer, one
vectorised environment step stored in it, updates once the buffer is warm, and keeping the
best parameters of the periodic evaluations. Everything is jittable."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError


def check_trainer_config(config, positive: tuple[str, ...]) -> None:
    """The checks every off-policy trainer's config shares: counts >= 1, enough steps for the
    evaluations, and a discount in (0, 1]."""
    for name in positive:
        if getattr(config, name) < 1:
            raise GailjaxError(f"{name}: expected >= 1, got {getattr(config, name)}")
    if config.total_steps < config.n_envs * config.n_evals:
        raise GailjaxError(
            f"total_steps: {config.total_steps} is too few for {config.n_envs} environments and "
            f"{config.n_evals} evaluations"
        )
    if not 0.0 < config.gamma <= 1.0:
        raise GailjaxError(f"gamma: expected 0 < gamma <= 1, got {config.gamma}")


class TrainerConfig:
    """What an off-policy trainer's frozen config shares (a mixin, no fields): the checks of
    :func:`check_trainer_config` on the counts named in ``POSITIVE``, the vector steps between
    evaluations, and a plain dict."""

    POSITIVE: tuple[str, ...] = ()

    def __post_init__(self):
        check_trainer_config(self, self.POSITIVE)

    @property
    def steps_per_eval(self) -> int:
        """Vector steps between evaluations."""
        return self.total_steps // (self.n_envs * self.n_evals)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class Replay(NamedTuple):
    """A ring buffer of transitions."""

    obs: jax.Array
    actions: jax.Array
    rewards: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    position: jax.Array  # next write index
    size: jax.Array


def empty_replay(size: int, obs_dim: int, action_shape=(), action_dtype=jnp.int32) -> Replay:
    return Replay(
        obs=jnp.zeros((size, obs_dim), jnp.float32),
        actions=jnp.zeros((size, *action_shape), action_dtype),
        rewards=jnp.zeros(size, jnp.float32),
        next_obs=jnp.zeros((size, obs_dim), jnp.float32),
        terminated=jnp.zeros(size, bool),
        position=jnp.int32(0),
        size=jnp.int32(0),
    )


def step_and_store(env: EnvSpec, rb: Replay, obs, env_state, action, key):
    """One step of every environment (auto-reset), its transitions written into ``rb``;
    returns ``(rb, next_obs, env_state)``. The stored next state of an ended episode is its
    final observation, not the reset one."""
    n_envs, n = obs.shape[0], rb.obs.shape[0]
    next_obs, env_state, reward, terminated, _, info = jax.vmap(
        env.env.step, in_axes=(0, 0, 0, None)
    )(jax.random.split(key, n_envs), env_state, action, env.params)
    write = (rb.position + jnp.arange(n_envs)) % n
    rb = Replay(
        obs=rb.obs.at[write].set(obs),
        actions=rb.actions.at[write].set(action),
        rewards=rb.rewards.at[write].set(reward.astype(jnp.float32)),
        next_obs=rb.next_obs.at[write].set(info["final_observation"]),
        terminated=rb.terminated.at[write].set(terminated),
        position=(rb.position + n_envs) % n,
        size=jnp.minimum(rb.size + n_envs, n),
    )
    return rb, next_obs, env_state


def learn_when_ready(update: Callable, learner, rb: Replay, key, n_updates: int, ready):
    """``n_updates`` calls of ``update(learner, key, rb)`` where ``ready``, else nothing."""

    def learn(state):
        keys = jax.random.split(key, n_updates)
        state, _ = jax.lax.scan(lambda s, k: (update(s, k, rb), None), state, keys)
        return state

    return jax.lax.cond(ready, learn, lambda s: s, learner)


class Best(NamedTuple):
    """The best parameters so far, by the mean return of the periodic evaluations."""

    params: Any
    mean_return: jax.Array


def keep_best(best: Best, params, mean_return) -> Best:
    """``params`` if their evaluation is at least as good as the best so far (ties: later)."""
    better = mean_return >= best.mean_return
    return Best(
        params=jax.tree.map(lambda b, q: jnp.where(better, q, b), best.params, params),
        mean_return=jnp.where(better, mean_return, best.mean_return),
    )
