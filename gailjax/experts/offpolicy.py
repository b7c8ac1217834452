"""gailjax's one off-policy training loop, which the double DQN and TD3 trainers share.

The whole of training is one jitted ``lax.scan`` of ``n_evals`` chunks; a chunk is a
``lax.scan`` of ``steps_per_eval`` vector steps, then an evaluation of the current
parameters through the one rollout function, keeping the best evaluated ones (off-policy
training curves are noisy; picking the best checkpoint is standard and makes the zoo
reproducible). A vector step acts in every environment, stores the transitions in a uniform
replay buffer (the true next observation, gymnax's ``final_observation``, not the auto-reset
one) and, once ``learning_starts`` environment steps are in it, makes ``updates_per_step``
updates. What differs between the algorithms is an :class:`Algorithm`: its parameters and
optimiser state, how it acts and explores, how it updates, and the policy it evaluates.
Everything here is jittable but :func:`train`, which runs the loop with a progress bar.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError
from gailjax.policies import Expert
from gailjax.rollout import as_key, rollout_batch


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


def sample_batch(rb: Replay, key, batch_size: int):
    """A uniform minibatch of ``rb``'s stored transitions: ``(obs, actions, rewards, next_obs,
    terminated)``, ``terminated`` as float32."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(rb.size, 1))
    return (
        rb.obs[idx],
        rb.actions[idx],
        rb.rewards[idx],
        rb.next_obs[idx],
        rb.terminated[idx].astype(jnp.float32),
    )


class TrainState(NamedTuple):
    """The whole trainer's state, carried through the loop's ``lax.scan``."""

    learner: Any  # the algorithm's: parameters, target parameters, optimiser states
    replay: Replay
    obs: jax.Array  # [n_envs, obs_dim]
    env_state: Any
    env_steps: jax.Array
    exploration: Any  # the algorithm's per-environment exploration state


class Algorithm(Protocol):
    """What an off-policy algorithm plugs into the loop. An algorithm is a pytree (a flax
    ``struct.PyTreeNode``) holding its ``env`` (traced: its physical parameters) and, as static
    fields, its networks and ``config``; every method is jittable."""

    name: ClassVar[str]  # "DQN", "TD3": the progress bar's label
    # How many PRNG keys :meth:`act` takes. The loop splits each vector step's key into these
    # and one each for the environments and the updates, in that order: DQN's 3 and TD3's 1
    # are the splits the zoo was trained with (one key split further would change its bits).
    act_keys: ClassVar[int]
    env: EnvSpec
    config: Any  # a TrainerConfig

    def init(self, key) -> tuple[Any, Any]:
        """The initial learner and exploration state."""

    def act(self, state: TrainState, *keys) -> tuple[jax.Array, Any]:
        """Every environment's action (exploring) and the next exploration state."""

    def update(self, learner, key, rb: Replay):
        """One update of the learner from the replay buffer."""

    def params(self, learner):
        """The parameters evaluated, kept when best, and returned."""

    def expert(self, params) -> Expert:
        """The policy evaluated (built unchecked: ``params`` are traced)."""


def init_state(algorithm: Algorithm, key_init, key_reset) -> TrainState:
    env, c = algorithm.env, algorithm.config
    learner, exploration = algorithm.init(key_init)
    obs, env_state = jax.vmap(env.env.reset, in_axes=(0, None))(
        jax.random.split(key_reset, c.n_envs), env.params
    )
    space = env.action_space
    replay = empty_replay(c.buffer_size, env.obs_dim, space.shape, space.dtype)
    return TrainState(learner, replay, obs, env_state, jnp.int32(0), exploration)


def vector_step(algorithm: Algorithm, state: TrainState, step_key):
    """One step of every environment, stored, then ``updates_per_step`` updates once
    ``learning_starts`` steps are in the buffer."""
    c = algorithm.config
    *act_keys, key_env, key_upd = jax.random.split(step_key, algorithm.act_keys + 2)
    action, exploration = algorithm.act(state, *act_keys)
    rb, next_obs, env_state = step_and_store(
        algorithm.env, state.replay, state.obs, state.env_state, action, key_env
    )
    env_steps = state.env_steps + c.n_envs
    ready = env_steps >= c.learning_starts
    learner = learn_when_ready(
        algorithm.update, state.learner, rb, key_upd, c.updates_per_step, ready
    )
    return TrainState(learner, rb, next_obs, env_state, env_steps, exploration), None


def chunk(algorithm: Algorithm, carry, chunk_key):
    """``steps_per_eval`` vector steps, then an evaluation of the algorithm's policy (greedy,
    deterministic); keep the best parameters."""
    state, best = carry
    c = algorithm.config
    key_steps, key_eval = jax.random.split(chunk_key)
    state, _ = jax.lax.scan(
        functools.partial(vector_step, algorithm),
        state,
        jax.random.split(key_steps, c.steps_per_eval),
    )
    params = algorithm.params(state.learner)
    policy = algorithm.expert(params)
    mean_return = rollout_batch(algorithm.env, policy, key_eval, c.eval_episodes).returns.mean()
    jax.debug.callback(_report_progress, mean_return)
    best = keep_best(best, params, mean_return)
    return (state, best), mean_return


def _train(algorithm: Algorithm, key: jax.Array):
    key_init, key_reset, key_loop = jax.random.split(key, 3)
    state = init_state(algorithm, key_init, key_reset)
    best = Best(algorithm.params(state.learner), jnp.float32(-jnp.inf))
    (_, best), eval_returns = jax.lax.scan(
        functools.partial(chunk, algorithm),
        (state, best),
        jax.random.split(key_loop, algorithm.config.n_evals),
    )
    return best.params, eval_returns


# the algorithm's networks and config are static fields of its pytree: hashed into the compiled
# trainer, which compiles once per environment, networks and config
_train_jit = jax.jit(_train)


# Progress is reported through one module-level host function (a fresh callback per call would
# change the compiled function's identity and recompile the trainer every time).
_PROGRESS_BARS: list = []


def _report_progress(mean_return) -> None:
    for bar in _PROGRESS_BARS:
        bar.set_postfix_str(f"greedy return {float(mean_return):.1f}", refresh=False)
        bar.update(1)


class Trained(NamedTuple):
    """What :func:`train` gives each trainer to build its result from."""

    params: Any  # the best evaluated parameters
    eval_returns: np.ndarray  # [n_evals] mean return of the evaluated policy at each evaluation
    eval_env_steps: np.ndarray  # [n_evals] environment steps at each evaluation
    best_eval_return: float
    seconds: float


def train(algorithm: Algorithm, seed: int, *, progress: bool = False) -> Trained:
    """Run the loop for ``algorithm`` from ``seed``: the same seed, environment, networks and
    config give the same parameters. ``progress=True`` shows a bar, one tick per evaluation."""
    env, c = algorithm.env, algorithm.config
    started = time.perf_counter()
    bar = tqdm(
        total=c.n_evals, desc=f"{algorithm.name} {env.name}", unit="eval", disable=not progress
    )
    _PROGRESS_BARS.append(bar)
    try:
        best_params, eval_returns = _train_jit(algorithm, as_key(seed))
        eval_returns = np.asarray(jax.block_until_ready(eval_returns))
        jax.effects_barrier()
    finally:
        _PROGRESS_BARS.remove(bar)
        bar.close()
    seconds = time.perf_counter() - started
    return Trained(
        params=best_params,
        eval_returns=eval_returns,
        eval_env_steps=(np.arange(c.n_evals) + 1) * c.steps_per_eval * c.n_envs,
        best_eval_return=float(eval_returns.max()),
        seconds=seconds,
    )
