"""GAIL with decision trees: the paper's Algorithm 1, with its four options.

Per epoch (``../shared/design/ALGORITHMS.md`` spells it out; N = |tau_E|, the first 20% of each
set held out from discriminator training):

1. evaluate the tree T over ``n_eval_episodes``; stop early if its mean return reaches the
   expert's and its std is no larger;
2. generator pairs tau_G: T's own rollouts, episode after episode, until N pairs
   (``own_generator_trajectories``), else ``(s, T(s))`` for the states of tau_E;
3. train the discriminator D (never re-initialised) for ``disc_steps`` full-batch steps on
   ``x = [s, a (, c(s) if discriminate_with_cost)]``, expert = 1, generator = 0;
4. pool = tau_E ++ tau_G; with ``sample_with_cost``, draw 2N pairs from it with replacement,
   ``P(pair) = c(s) / sum c``; keep each pair independently with probability ``D(x)``;
5. refit T from scratch on the kept pairs (if any);
6. with ``access_to_expert``, roll T out for ``n_extra_episodes`` and add every visited state
   to tau_E, labelled by the expert (the DAgger step).

The tree returned is the candidate with the highest mean evaluation return over all epochs,
the starting tree included (Follow-The-Leader).

Everything but the scikit-learn fit runs in two jitted functions per epoch (:func:`_select` for
steps 2-4, :func:`_aggregate` for step 6), over fixed-capacity buffers: after the first epoch,
nothing recompiles, in this run or any later one of the same shapes.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import costs as costs_lib
from gailjax import discriminator as disc
from gailjax import envs as envs_lib
from gailjax import trees
from gailjax.algorithms.base import Candidate, Extraction, extraction_from_candidates
from gailjax.envs import EnvSpec
from gailjax.metrics import evaluate, policy_actions
from gailjax.policies import Policy, check_expert_for_env
from gailjax.rollout import (
    PairBuffer,
    _check_positive_int,
    append_pairs,
    as_key,
    empty_buffer,
    paired_states,
    rollout,
    rollout_batch,
)


@dataclasses.dataclass(frozen=True)
class GAILConfig:
    """Settings of one GAIL run; the defaults are the paper's."""

    depth: int = 3
    epochs: int = 10
    disc_steps: int = 500
    n_expert_episodes: int = 1
    n_extra_episodes: int = 1
    n_eval_episodes: int = 50
    own_generator_trajectories: bool = False
    access_to_expert: bool = False
    sample_with_cost: bool = False
    discriminate_with_cost: bool = False
    cost: str = "viper"  # "viper" | "paper_text" | "paper_code" (see gailjax.costs)
    pairing: str = "state"  # "next_state" reproduces the original code's shifted pairs
    ccp_alpha: float = trees.PAPER_CCP_ALPHA
    early_stop: bool = True
    generator_chunk: int = 16  # episodes per rollout call while collecting tau_G

    def __post_init__(self):
        trees.check_depth(self.depth)
        for name in (
            "epochs",
            "disc_steps",
            "n_expert_episodes",
            "n_eval_episodes",
            "generator_chunk",
        ):
            _check_positive_int(getattr(self, name), name)
        if self.access_to_expert:
            _check_positive_int(self.n_extra_episodes, "n_extra_episodes")
        if self.cost not in costs_lib.COST_FORMULAS:
            raise ValueError(f"cost: expected one of {costs_lib.COST_FORMULAS}, got {self.cost!r}")
        if self.pairing not in ("state", "next_state"):
            raise ValueError(f"pairing: expected 'state' or 'next_state', got {self.pairing!r}")

    @property
    def uses_cost(self) -> bool:
        return self.sample_with_cost or self.discriminate_with_cost

    def expert_capacity(self, max_steps: int) -> int:
        """Room for tau_E at its largest: the initial episodes plus every DAgger step's."""
        extra = self.epochs * self.n_extra_episodes if self.access_to_expert else 0
        return (self.n_expert_episodes + extra) * max_steps

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def epoch_spec(self) -> EpochSpec:
        """The settings the jitted epoch functions depend on (and are compiled for)."""
        return EpochSpec(
            disc_steps=self.disc_steps,
            n_extra_episodes=self.n_extra_episodes,
            own_generator_trajectories=self.own_generator_trajectories,
            sample_with_cost=self.sample_with_cost,
            discriminate_with_cost=self.discriminate_with_cost,
            cost=self.cost,
            pairing=self.pairing,
            generator_chunk=self.generator_chunk,
        )


@dataclasses.dataclass(frozen=True)
class EpochSpec:
    """Static part of a GAIL epoch: runs that differ only in epochs, depth, evaluation or
    pruning share compiled code."""

    disc_steps: int
    n_extra_episodes: int
    own_generator_trajectories: bool
    sample_with_cost: bool
    discriminate_with_cost: bool
    cost: str
    pairing: str
    generator_chunk: int


def gail(
    env: str | EnvSpec,
    expert: Policy,
    config: GAILConfig = GAILConfig(),
    seed: int = 0,
) -> Extraction:
    """Extract a decision tree from ``expert`` with GAIL (Algorithm 1); deterministic per seed."""
    env = envs_lib.make(env)
    if not isinstance(config, GAILConfig):
        raise TypeError(f"config: expected a GAILConfig, got {type(config).__name__}")
    check_expert_for_env(expert, env)
    if config.uses_cost:
        costs_lib.check_expert_has_values(expert, "sample_with_cost / discriminate_with_cost")
    key = as_key(seed)
    key_expert_eval, key_data, key_start, key_disc, key_epochs = jax.random.split(key, 5)

    expert_stats = evaluate(env, expert, key_expert_eval, config.n_eval_episodes)
    capacity = config.expert_capacity(env.max_steps)
    traj = rollout(env, expert, key_data, config.n_expert_episodes)
    data = append_pairs(
        empty_buffer(capacity, env.obs_dim),
        paired_states(traj, config.pairing),
        traj.actions,
        traj.mask,
    )
    if config.uses_cost and config.cost == "paper_code":
        _warn_about_paper_code_costs(expert, data, env)

    tree = _starting_tree(env, key_start, config, seed)
    arrays = trees.compile_tree(tree, config.depth)
    input_dim = env.obs_dim + 1 + int(config.discriminate_with_cost)
    disc_state = disc.init(key_disc, input_dim)

    candidates: list[Candidate] = []
    history: list[dict] = []
    stopped_early = False
    label = "start"
    for epoch in range(1, config.epochs + 1):
        key_eval, key_select, key_aggregate = jax.random.split(
            jax.random.fold_in(key_epochs, epoch), 3
        )
        stats = evaluate(env, trees.as_policy(arrays), key_eval, config.n_eval_episodes)
        candidates.append(Candidate(label=label, tree=tree, arrays=arrays, reward=stats))
        if config.early_stop and stats.mean >= expert_stats.mean and stats.std <= expert_stats.std:
            stopped_early = True
            break
        disc_state, pool_states, pool_actions, keep, info = _select_jit(
            env, expert, arrays, disc_state, data, key_select, config.epoch_spec
        )
        keep = np.asarray(keep)
        record = {
            "epoch": epoch,
            "reward_before": stats.mean,
            "n_expert_pairs": int(data.count),
            "n_kept": int(keep.sum()),
            **{k: float(v) for k, v in info.items()},
        }
        if keep.any():
            tree = trees.fit(
                np.asarray(pool_states)[keep],
                np.asarray(pool_actions)[keep],
                max_depth=config.depth,
                ccp_alpha=config.ccp_alpha,
                random_state=seed,
            )
            arrays = trees.compile_tree(tree, config.depth)
        label = f"epoch {epoch}"
        if config.access_to_expert:
            data = _aggregate_jit(env, expert, arrays, data, key_aggregate, config.epoch_spec)
        history.append(record)
    if not stopped_early:
        key_final = jax.random.fold_in(key_epochs, config.epochs + 1)
        stats = evaluate(env, trees.as_policy(arrays), key_final, config.n_eval_episodes)
        candidates.append(Candidate(label=label, tree=tree, arrays=arrays, reward=stats))

    return extraction_from_candidates(
        "gail",
        env.name,
        candidates,
        config={
            **config.to_dict(),
            "seed": seed,
            "stopped_early": stopped_early,
            "expert_reward": expert_stats.to_dict(),
        },
        expert_data=data.to_dataset(),
        history=history,
    )


def _starting_tree(env: EnvSpec, key, config: GAILConfig, seed: int):
    """T0: a tree fitted on two reset states labelled 0 and 1 (a near-random policy)."""
    states = jax.vmap(lambda k: env.env.reset_env(k, env.params)[0])(jax.random.split(key, 2))
    return trees.fit(
        np.asarray(states, np.float32),
        np.array([0, 1]),
        max_depth=config.depth,
        ccp_alpha=config.ccp_alpha,
        random_state=seed,
    )


def _features(expert, states, actions, config: EpochSpec):
    """Discriminator inputs ``[s, a (, c(s))]``, the action as its integer index."""
    parts = [states, actions[:, None].astype(jnp.float32)]
    if config.discriminate_with_cost:
        parts.append(costs_lib.action_costs(expert, states, config.cost)[:, None])
    return jnp.concatenate(parts, axis=1)


def _generator_pairs(env, arrays, data: PairBuffer, key, config: EpochSpec):
    """tau_G: T's own rollouts until N pairs (episode after episode), or (s, T(s)) on tau_E."""
    tree_policy = trees.as_policy(arrays)
    if not config.own_generator_trajectories:
        return data.states, trees.predict_batch(arrays, data.states)

    def collecting(carry):
        buffer, _ = carry
        return buffer.count < data.count

    def collect(carry):
        buffer, key_loop = carry
        key_loop, key_roll = jax.random.split(key_loop)
        traj = rollout_batch(env, tree_policy, key_roll, config.generator_chunk)
        states = paired_states(traj, config.pairing)
        return append_pairs(buffer, states, traj.actions, traj.mask), key_loop

    buffer, _ = jax.lax.while_loop(
        collecting, collect, (empty_buffer(data.capacity, env.obs_dim), key)
    )
    return buffer.states, buffer.actions


def _select(env, expert, arrays, disc_state, data: PairBuffer, key, config: EpochSpec):
    """Steps 2-4: generator pairs, discriminator training, cost sampling, acceptance."""
    key_gen, key_train, key_draw, key_accept = jax.random.split(key, 4)
    n = data.count
    n_val = (n // 5).astype(jnp.int32)  # floor(0.2 N): held out, only reported
    rows = jnp.arange(data.capacity)
    valid = rows < n
    train_rows = valid & (rows >= n_val)
    val_rows = valid & (rows < n_val)

    gen_states, gen_actions = _generator_pairs(env, arrays, data, key_gen, config)
    expert_x = _features(expert, data.states, data.actions, config)
    gen_x = _features(expert, gen_states, gen_actions, config)
    disc_state, disc_metrics = disc.train(
        disc_state, expert_x, train_rows, gen_x, train_rows, key_train, config.disc_steps
    )

    pool_states = jnp.concatenate([data.states, gen_states])
    pool_actions = jnp.concatenate([data.actions, gen_actions])
    pool_x = jnp.concatenate([expert_x, gen_x])
    pool_valid = jnp.concatenate([valid, valid])
    if config.sample_with_cost:
        weights = costs_lib.sampling_weights(
            costs_lib.action_costs(expert, pool_states, config.cost), pool_valid
        )
        draws = costs_lib.draw_with_replacement(key_draw, weights, pool_states.shape[0])
        pool_states, pool_actions, pool_x = pool_states[draws], pool_actions[draws], pool_x[draws]
        pool_valid = jnp.arange(pool_states.shape[0]) < 2 * n  # 2N draws with replacement
    p_expert = disc.prob_expert(disc_state.params, pool_x)
    keep = pool_valid & (jax.random.uniform(key_accept, p_expert.shape) < p_expert)

    def held_out_accuracy():
        p_e = disc.prob_expert(disc_state.params, expert_x)
        p_g = disc.prob_expert(disc_state.params, gen_x)
        w = val_rows.astype(jnp.float32)
        correct = jnp.sum(w * (p_e > 0.5)) + jnp.sum(w * (p_g < 0.5))
        return correct / jnp.maximum(2 * w.sum(), 1.0)

    info = {
        "disc_loss_first": disc_metrics.loss_first,
        "disc_loss_last": disc_metrics.loss_last,
        "disc_train_accuracy": disc_metrics.accuracy,
        "disc_heldout_accuracy": held_out_accuracy(),
        "mean_p_expert": jnp.sum(p_expert * pool_valid) / jnp.maximum(pool_valid.sum(), 1),
    }
    return disc_state, pool_states, pool_actions, keep, info


def _aggregate(env, expert, arrays, data: PairBuffer, key, config: EpochSpec) -> PairBuffer:
    """Step 6: every state the tree visits in ``n_extra_episodes``, labelled by the expert."""
    traj = rollout_batch(env, trees.as_policy(arrays), key, config.n_extra_episodes)
    labels = policy_actions(expert, traj.obs.reshape(-1, env.obs_dim), key)
    labels = labels.reshape(traj.actions.shape)
    return append_pairs(data, paired_states(traj, config.pairing), labels, traj.mask)


_select_jit = jax.jit(_select, static_argnames=("config",))
_aggregate_jit = jax.jit(_aggregate, static_argnames=("config",))


def _warn_about_paper_code_costs(expert, data: PairBuffer, env: EnvSpec) -> None:
    c = np.asarray(costs_lib.action_costs(expert, data.states, "paper_code"))[: int(data.count)]
    bad = (~np.isfinite(c)) | (c <= 0)
    if bad.any():
        warnings.warn(
            f"cost='paper_code' is <= 0 or not finite on {bad.mean():.0%} of {env.name}'s expert "
            "states (the Q-values sum to <= 0 there); as sampling weights those states get 0, "
            "and if all do, sampling is uniform. cost='viper' (max Q - min Q) has no such "
            "problem.",
            stacklevel=3,
        )
