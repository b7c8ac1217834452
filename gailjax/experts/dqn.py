"""A DQN trainer in JAX: double DQN plugged into the off-policy loop of
:mod:`gailjax.experts.offpolicy` (the whole of training is one jitted ``lax.scan``).

Double DQN with a target network, a uniform replay buffer, a linear epsilon schedule, Huber
loss, Adam with gradient clipping, and parallel environments. The TD target bootstraps through
time-limit truncation but never through termination:

    y = r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a))

where ``s'`` is the true next observation (gymnax's ``final_observation``, not the auto-reset
one). The loop evaluates the greedy policy ``n_evals`` times during training and keeps the best
evaluated parameters.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from gailjax import envs as envs_lib
from gailjax.constructors import expert_from_flax
from gailjax.envs import EnvSpec
from gailjax.experts import offpolicy
from gailjax.experts.offpolicy import Replay, TrainerConfig, TrainState, sample_batch
from gailjax.host import require_jax
from gailjax.policies import Expert


class QNetwork(nn.Module):
    """MLP from one observation to Q-values, with a fixed input normalisation
    ``(obs - obs_offset) / obs_scale`` (constants, not trained: part of the network's config)."""

    n_actions: int
    hidden: tuple[int, ...] = (64, 64)
    obs_offset: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = jnp.asarray(obs, jnp.float32)
        if self.obs_offset is not None:
            x = x - jnp.asarray(self.obs_offset, jnp.float32)
        if self.obs_scale is not None:
            x = x / jnp.asarray(self.obs_scale, jnp.float32)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.n_actions)(x)


@dataclasses.dataclass(frozen=True)
class DQNConfig(TrainerConfig):
    """Static DQN settings (all hashed into the compiled trainer)."""

    total_steps: int = 200_000  # environment steps, all parallel environments together
    n_envs: int = 16
    hidden: tuple[int, ...] = (64, 64)
    obs_offset: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None
    learning_rate: float = 5e-4
    gamma: float = 0.99
    buffer_size: int = 50_000
    batch_size: int = 128
    learning_starts: int = 5_000  # environment steps before the first update
    updates_per_step: int = 1  # gradient updates per vector step (n_envs environment steps)
    target_update_interval: int = 500  # gradient updates between hard target-network copies
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_fraction: float = 0.3  # of total_steps
    # Temporally extended exploration (ez-greedy, Dabney et al. 2021): a random action, once
    # drawn, is repeated for a duration drawn uniformly from 1..max_explore_repeat steps.
    # 1 is plain epsilon-greedy; longer runs build momentum in MountainCar and Acrobot.
    max_explore_repeat: int = 1
    max_grad_norm: float = 10.0
    n_evals: int = 20
    eval_episodes: int = 32

    POSITIVE = (
        "total_steps",
        "n_envs",
        "buffer_size",
        "batch_size",
        "n_evals",
        "eval_episodes",
        "target_update_interval",
        "updates_per_step",
    )


class DQNResult(NamedTuple):
    expert: Expert
    module: QNetwork
    params: dict
    eval_returns: np.ndarray  # [n_evals] mean greedy return at each evaluation
    eval_env_steps: np.ndarray  # [n_evals] environment steps at each evaluation
    best_eval_return: float
    seconds: float


def make_network(env: EnvSpec, config: DQNConfig) -> QNetwork:
    return QNetwork(
        n_actions=env.n_actions,
        hidden=tuple(config.hidden),
        obs_offset=config.obs_offset,
        obs_scale=config.obs_scale,
    )


def network_expert(module: QNetwork, params, env: EnvSpec, *, name: str, check=True) -> Expert:
    return expert_from_flax(
        module,
        params,
        obs_dim=env.obs_dim,
        n_actions=env.n_actions,
        kind="q_values",
        name=name,
        check=check,
    )


def train(
    env: str | EnvSpec, config: DQNConfig = DQNConfig(), seed: int = 0, *, progress: bool = False
) -> DQNResult:
    """Train a DQN expert on ``env``; the same seed and config give the same parameters.

    ``progress=True`` shows a progress bar, one tick per evaluation.
    """
    env = envs_lib.make(env)
    require_jax(
        env,
        "train-expert",
        "expert training steps thousands of environments inside jit",
        "train an expert elsewhere (Stable-Baselines3) and load it with --expert sb3:PATH.zip",
    )
    module = make_network(env, config)
    trained = offpolicy.train(DoubleDQN(env, module, config), seed, progress=progress)
    expert = network_expert(module, trained.params, env, name=f"DQN {env.name} seed {seed}")
    return DQNResult(
        expert=expert,
        module=module,
        params=trained.params,
        eval_returns=trained.eval_returns,
        eval_env_steps=trained.eval_env_steps,
        best_eval_return=trained.best_eval_return,
        seconds=trained.seconds,
    )


def double_dqn_targets(rewards, terminated, next_q_online, next_q_target, gamma):
    """``r + gamma (1 - terminated) Q_target(s', argmax_a Q_online(s', a))`` per transition.

    Only termination cuts the bootstrap: a transition cut by the time limit (truncated, not
    terminated) still bootstraps from ``s'``, since the task itself had not ended there.
    """
    next_action = jnp.argmax(next_q_online, axis=-1)
    next_q = jnp.take_along_axis(next_q_target, next_action[..., None], axis=-1)[..., 0]
    return rewards + gamma * (1.0 - jnp.asarray(terminated, jnp.float32)) * next_q


class Learner(NamedTuple):
    """What a gradient step changes (the optax pattern: parameters and optimiser state)."""

    params: Any
    target_params: Any
    opt_state: Any
    n_updates: jax.Array


class Exploration(NamedTuple):
    """Per environment: the random action being repeated and how many steps it has left."""

    action: jax.Array
    left: jax.Array


class DoubleDQN(struct.PyTreeNode):
    """Double DQN on ``n_envs`` vectorised environments, an
    :class:`~gailjax.experts.offpolicy.Algorithm`; every method is jittable."""

    name: ClassVar[str] = "DQN"
    act_keys: ClassVar[int] = 3
    env: EnvSpec
    module: QNetwork = struct.field(pytree_node=False)
    config: DQNConfig = struct.field(pytree_node=False)

    @property
    def optimizer(self):
        c = self.config
        return optax.chain(optax.clip_by_global_norm(c.max_grad_norm), optax.adam(c.learning_rate))

    def q_batch(self, params, obs):
        return jax.vmap(self.module.apply, in_axes=(None, 0))(params, obs)

    def init(self, key) -> tuple[Learner, Exploration]:
        c = self.config
        params = self.module.init(key, jnp.zeros(self.env.obs_dim, jnp.float32))
        learner = Learner(params, params, self.optimizer.init(params), jnp.int32(0))
        idle = Exploration(jnp.zeros(c.n_envs, jnp.int32), jnp.zeros(c.n_envs, jnp.int32))
        return learner, idle

    def td_loss(self, params, target_params, batch):
        obs_b, act_b, rew_b, next_b, term_b = batch
        q = jnp.take_along_axis(self.q_batch(params, obs_b), act_b[:, None], axis=1)[:, 0]
        target = double_dqn_targets(
            rew_b,
            term_b,
            self.q_batch(params, next_b),
            self.q_batch(target_params, next_b),
            self.config.gamma,
        )
        return optax.huber_loss(q, jax.lax.stop_gradient(target)).mean()

    def update(self, learner: Learner, key_sample, rb: Replay) -> Learner:
        """One Adam step on a uniform minibatch; the target network copied every
        ``target_update_interval`` updates."""
        c = self.config
        batch = sample_batch(rb, key_sample, c.batch_size)
        grads = jax.grad(self.td_loss)(learner.params, learner.target_params, batch)
        updates, opt_state = self.optimizer.update(grads, learner.opt_state, learner.params)
        params = optax.apply_updates(learner.params, updates)
        n_updates = learner.n_updates + 1
        copy = n_updates % c.target_update_interval == 0
        target = jax.tree.map(lambda t, q: jnp.where(copy, q, t), learner.target_params, params)
        return Learner(params, target, opt_state, n_updates)

    def act(self, state: TrainState, key_eps, key_rand, key_len):
        """epsilon-greedy with repeated random actions (runs of 1..max_explore_repeat)."""
        c, (explore_action, explore_left) = self.config, state.exploration
        eps = jnp.clip(
            c.eps_start + (c.eps_end - c.eps_start) * state.env_steps / self.decay_steps,
            c.eps_end,
            c.eps_start,
        )
        greedy = jnp.argmax(self.q_batch(state.learner.params, state.obs), axis=1)
        new_run = (explore_left == 0) & (jax.random.uniform(key_eps, (c.n_envs,)) < eps)
        random_action = jax.random.randint(key_rand, (c.n_envs,), 0, self.env.n_actions)
        run_length = jax.random.randint(key_len, (c.n_envs,), 1, c.max_explore_repeat + 1)
        explore_action = jnp.where(new_run, random_action, explore_action)
        explore_left = jnp.where(new_run, run_length, explore_left)
        action = jnp.where(explore_left > 0, explore_action, greedy.astype(jnp.int32))
        return action, Exploration(explore_action, jnp.maximum(explore_left - 1, 0))

    @property
    def decay_steps(self) -> float:
        return max(self.config.eps_decay_fraction * self.config.total_steps, 1.0)

    def params(self, learner: Learner):
        return learner.params

    def expert(self, params) -> Expert:
        """The greedy policy of ``params``."""
        return network_expert(self.module, params, self.env, name="dqn (training)", check=False)
