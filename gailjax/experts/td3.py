"""A TD3 trainer in JAX for continuous actions, plugged into the off-policy loop of
:mod:`gailjax.experts.offpolicy` that the DQN trainer uses too (one jitted ``lax.scan``).

TD3 (Fujimoto et al. 2018): a deterministic actor ``mu(s)`` in the action box, twin critics
``Q_1, Q_2``, target networks updated by Polyak averaging, target-policy smoothing and delayed
actor updates. The critic target bootstraps through time-limit truncation but never through
termination:

    a'  = clip(mu_target(s') + clip(eps, -c, c), low, high),   eps ~ N(0, sigma^2)
    y   = r + gamma * (1 - terminated) * min_i Q_i,target(s', a')
    L_Q = mean_i (Q_i(s, a) - y)^2,            L_mu = -Q_1(s, mu(s))  (every policy_delay updates)

where ``s'`` is the true next observation (gymnax's ``final_observation``). Exploration adds
AR(1) noise to the actor's action, ``n_t = rho n_{t-1} + sqrt(1 - rho^2) xi_t`` (``rho`` =
``noise_correlation``; 0 is plain Gaussian noise, near 1 holds a push for many steps, which is
what finds MountainCarContinuous's goal). The loop evaluates the deterministic actor ``n_evals``
times and keeps the best evaluated parameters. The expert's critic ``Q(s, a)`` is
``min(Q_1, Q_2)``.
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
from gailjax.errors import GailjaxError
from gailjax.experts import offpolicy
from gailjax.experts.offpolicy import Replay, TrainerConfig, TrainState, sample_batch
from gailjax.host import require_jax
from gailjax.policies import Expert


def _normalised(obs, offset, scale) -> jax.Array:
    x = jnp.asarray(obs, jnp.float32)
    if offset is not None:
        x = x - jnp.asarray(offset, jnp.float32)
    if scale is not None:
        x = x / jnp.asarray(scale, jnp.float32)
    return x


class Actor(nn.Module):
    """MLP from one observation to an action in ``[action_low, action_high]`` (a scaled tanh),
    with the fixed input normalisation ``(obs - obs_offset) / obs_scale``."""

    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    hidden: tuple[int, ...] = (128, 128)
    obs_offset: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = _normalised(obs, self.obs_offset, self.obs_scale)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        unit = nn.tanh(nn.Dense(len(self.action_low))(x))
        low, high = jnp.asarray(self.action_low), jnp.asarray(self.action_high)
        return low + (unit + 1.0) * 0.5 * (high - low)


class _QHead(nn.Module):
    hidden: tuple[int, ...]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(1)(x)[..., 0]


class TwinCritic(nn.Module):
    """Two Q networks on ``[normalised obs, action]``; calling it gives ``min(Q_1, Q_2)`` of
    ONE state and action, :meth:`both` gives the pair."""

    hidden: tuple[int, ...] = (128, 128)
    obs_offset: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None

    def setup(self):
        self.q1 = _QHead(self.hidden)
        self.q2 = _QHead(self.hidden)

    def both(self, obs: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = jnp.concatenate([_normalised(obs, self.obs_offset, self.obs_scale), action], axis=-1)
        return self.q1(x), self.q2(x)

    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        q1, q2 = self.both(obs, action)
        return jnp.minimum(q1, q2)


@dataclasses.dataclass(frozen=True)
class TD3Config(TrainerConfig):
    """Static TD3 settings (all hashed into the compiled trainer). Noise scales are fractions
    of the half-range of each action dimension."""

    total_steps: int = 30_000  # environment steps, all parallel environments together
    n_envs: int = 4
    hidden: tuple[int, ...] = (128, 128)
    obs_offset: tuple[float, ...] | None = None
    obs_scale: tuple[float, ...] | None = None
    actor_learning_rate: float = 1e-3
    critic_learning_rate: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.005  # Polyak averaging of the target networks
    buffer_size: int = 100_000
    batch_size: int = 256
    learning_starts: int = 1_000  # environment steps of exploration noise alone
    updates_per_step: int = 4  # gradient updates per vector step (n_envs environment steps)
    policy_delay: int = 2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    exploration_noise: float = 0.1
    noise_correlation: float = 0.0  # rho of the AR(1) exploration noise
    n_evals: int = 20
    eval_episodes: int = 16

    POSITIVE = (
        "total_steps",
        "n_envs",
        "buffer_size",
        "batch_size",
        "n_evals",
        "eval_episodes",
        "updates_per_step",
        "policy_delay",
    )

    def __post_init__(self):
        super().__post_init__()
        if not 0.0 <= self.noise_correlation < 1.0:
            raise GailjaxError(
                f"noise_correlation: expected 0 <= rho < 1, got {self.noise_correlation}"
            )


class TD3Result(NamedTuple):
    expert: Expert
    actor: Actor
    critic: TwinCritic
    params: dict  # {"actor": ..., "critic": ...}
    eval_returns: np.ndarray  # [n_evals] mean deterministic return at each evaluation
    eval_env_steps: np.ndarray  # [n_evals] environment steps at each evaluation
    best_eval_return: float
    seconds: float


def make_networks(env: EnvSpec, config: TD3Config | dict) -> tuple[Actor, TwinCritic]:
    """The actor and twin critic for ``env`` (``config``: a TD3Config or its network fields)."""
    c = config.to_dict() if isinstance(config, TD3Config) else config
    offset = None if c.get("obs_offset") is None else tuple(c["obs_offset"])
    scale = None if c.get("obs_scale") is None else tuple(c["obs_scale"])
    hidden = tuple(c["hidden"])
    actor = Actor(env.action_low, env.action_high, hidden, offset, scale)
    return actor, TwinCritic(hidden, offset, scale)


def network_expert(
    actor: Actor, critic: TwinCritic, params, env: EnvSpec, *, name: str, check=True
) -> Expert:
    return expert_from_flax(
        actor,
        params["actor"],
        critic=critic,
        critic_params=params["critic"],
        obs_dim=env.obs_dim,
        action_low=env.action_low,
        action_high=env.action_high,
        name=name,
        check=check,
    )


def train(
    env: str | EnvSpec, config: TD3Config = TD3Config(), seed: int = 0, *, progress: bool = False
) -> TD3Result:
    """Train a TD3 expert on a continuous-action ``env``; the same seed and config give the
    same parameters. ``progress=True`` shows a progress bar, one tick per evaluation."""
    env = envs_lib.make(env)
    require_jax(
        env,
        "train-expert",
        "expert training steps thousands of environments inside jit",
        "train an expert elsewhere (Stable-Baselines3) and load it with --expert sb3:PATH.zip",
    )
    if not env.continuous:
        raise GailjaxError(
            f"env: TD3 trains continuous-action experts; {env.name} has discrete actions "
            "(use the DQN trainer, gailjax.experts.dqn)"
        )
    actor, critic = make_networks(env, config)
    trained = offpolicy.train(TD3(env, actor, critic, config), seed, progress=progress)
    name = f"TD3 {env.name} seed {seed}"
    expert = network_expert(actor, critic, trained.params, env, name=name)
    return TD3Result(
        expert=expert,
        actor=actor,
        critic=critic,
        params=trained.params,
        eval_returns=trained.eval_returns,
        eval_env_steps=trained.eval_env_steps,
        best_eval_return=trained.best_eval_return,
        seconds=trained.seconds,
    )


class Learner(NamedTuple):
    """What a gradient step changes: online and target parameters, optimiser states."""

    actor: Any
    critic: Any
    actor_target: Any
    critic_target: Any
    actor_opt: Any
    critic_opt: Any
    n_updates: jax.Array


class TD3(struct.PyTreeNode):
    """TD3 on ``n_envs`` vectorised environments, an
    :class:`~gailjax.experts.offpolicy.Algorithm`; every method is jittable. Its exploration
    state is the AR(1) noise, ``[n_envs, action_dim]`` of unit variance."""

    name: ClassVar[str] = "TD3"
    act_keys: ClassVar[int] = 1
    env: EnvSpec
    actor: Actor = struct.field(pytree_node=False)
    critic: TwinCritic = struct.field(pytree_node=False)
    config: TD3Config = struct.field(pytree_node=False)

    @property
    def low(self) -> jax.Array:
        return jnp.asarray(self.env.action_low, jnp.float32)

    @property
    def high(self) -> jax.Array:
        return jnp.asarray(self.env.action_high, jnp.float32)

    @property
    def half_range(self) -> jax.Array:
        return 0.5 * (self.high - self.low)

    def actor_optimizer(self):
        return optax.adam(self.config.actor_learning_rate)

    def critic_optimizer(self):
        return optax.adam(self.config.critic_learning_rate)

    def mu(self, actor_params, obs):
        return jax.vmap(self.actor.apply, in_axes=(None, 0))(actor_params, obs)

    def q_both(self, critic_params, obs, action):
        def one(o, a):
            return self.critic.apply(critic_params, o, a, method=TwinCritic.both)

        return jax.vmap(one)(obs, action)

    def init(self, key) -> tuple[Learner, jax.Array]:
        env, c = self.env, self.config
        key_actor, key_critic = jax.random.split(key)
        obs0 = jnp.zeros(env.obs_dim, jnp.float32)
        actor_params = self.actor.init(key_actor, obs0)
        critic_params = self.critic.init(
            key_critic, obs0, jnp.zeros(env.action_dim), method=TwinCritic.both
        )
        learner = Learner(
            actor=actor_params,
            critic=critic_params,
            actor_target=actor_params,
            critic_target=critic_params,
            actor_opt=self.actor_optimizer().init(actor_params),
            critic_opt=self.critic_optimizer().init(critic_params),
            n_updates=jnp.int32(0),
        )
        return learner, jnp.zeros((c.n_envs, env.action_dim), jnp.float32)

    def critic_loss(self, critic_params, learner: Learner, batch, key_noise):
        obs_b, act_b, rew_b, next_b, term_b = batch
        c = self.config
        eps = jax.random.normal(key_noise, act_b.shape) * c.policy_noise * self.half_range
        eps = jnp.clip(eps, -c.noise_clip * self.half_range, c.noise_clip * self.half_range)
        next_action = jnp.clip(self.mu(learner.actor_target, next_b) + eps, self.low, self.high)
        q1_next, q2_next = self.q_both(learner.critic_target, next_b, next_action)
        target = rew_b + c.gamma * (1.0 - term_b) * jnp.minimum(q1_next, q2_next)
        target = jax.lax.stop_gradient(target)
        q1, q2 = self.q_both(critic_params, obs_b, act_b)
        return jnp.mean((q1 - target) ** 2) + jnp.mean((q2 - target) ** 2)

    def actor_loss(self, actor_params, critic_params, obs_b):
        q1, _ = self.q_both(critic_params, obs_b, self.mu(actor_params, obs_b))
        return -jnp.mean(q1)

    def update(self, learner: Learner, key, rb: Replay) -> Learner:
        """One critic step on a uniform minibatch; every ``policy_delay`` updates an actor step
        and the Polyak averaging of both target networks."""
        c = self.config
        key_sample, key_noise = jax.random.split(key)
        batch = sample_batch(rb, key_sample, c.batch_size)
        grads = jax.grad(self.critic_loss)(learner.critic, learner, batch, key_noise)
        updates, critic_opt = self.critic_optimizer().update(grads, learner.critic_opt)
        critic = optax.apply_updates(learner.critic, updates)
        learner = learner._replace(
            critic=critic, critic_opt=critic_opt, n_updates=learner.n_updates + 1
        )

        def delayed(lr: Learner) -> Learner:
            grads = jax.grad(self.actor_loss)(lr.actor, lr.critic, batch[0])
            updates, actor_opt = self.actor_optimizer().update(grads, lr.actor_opt)
            actor = optax.apply_updates(lr.actor, updates)

            def polyak(target, online):
                return jax.tree.map(lambda t, o: (1 - c.tau) * t + c.tau * o, target, online)

            return lr._replace(
                actor=actor,
                actor_opt=actor_opt,
                actor_target=polyak(lr.actor_target, actor),
                critic_target=polyak(lr.critic_target, lr.critic),
            )

        return jax.lax.cond(learner.n_updates % c.policy_delay == 0, delayed, lambda x: x, learner)

    def act(self, state: TrainState, key_noise):
        """The actor's action plus AR(1) noise, clipped to the box; before ``learning_starts``
        the noise alone (at full half-range scale) around the box's centre."""
        c, rho = self.config, self.config.noise_correlation
        xi = jax.random.normal(key_noise, state.exploration.shape)
        noise = rho * state.exploration + jnp.sqrt(1.0 - rho**2) * xi
        centre = 0.5 * (self.low + self.high)
        warming_up = state.env_steps < c.learning_starts
        greedy = self.mu(state.learner.actor, state.obs)
        base = jnp.where(warming_up, centre, greedy)
        scale = jnp.where(warming_up, 1.0, c.exploration_noise)
        action = jnp.clip(base + scale * self.half_range * noise, self.low, self.high)
        return action, noise

    def params(self, learner: Learner) -> dict:
        return {"actor": learner.actor, "critic": learner.critic}

    def expert(self, params) -> Expert:
        """The deterministic actor of ``params``, with its critic."""
        return network_expert(
            self.actor, self.critic, params, self.env, name="td3 (training)", check=False
        )
