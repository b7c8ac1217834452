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

Lockstep: :func:`gail_group` runs several configurations together (one run is a group of
one). Per epoch, everything but the scikit-learn fits runs in three jitted calls for the whole
group: a batched evaluation rollout, :func:`_select_group` (steps 2-4, with the G
discriminators trained side by side) and :func:`_aggregate_group` (step 6). The options are
traced booleans and the buffers have fixed capacity, so after the first epoch nothing
recompiles, in this run or any later one of the same shapes. Random draws that index rows are
counter-based (:mod:`gailjax.hashing`), so a run gives the same tree alone or in a group.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import costs as costs_lib
from gailjax import discriminator as disc
from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.algorithms.base import Candidate, Extraction, extraction_from_candidates
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.hashing import uniform_at
from gailjax.metrics import evaluate, policy_actions, return_stats
from gailjax.policies import NONFINITE_ACTION, Policy, check_expert_for_env, nonfinite_message
from gailjax.rollout import (
    PairBuffer,
    _check_positive_int,
    append_pairs,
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
            raise GailjaxError(
                f"cost: expected one of {costs_lib.COST_FORMULAS}, got {self.cost!r}"
            )
        if isinstance(self.ccp_alpha, bool) or not isinstance(self.ccp_alpha, (int, float)):
            raise GailjaxError(f"ccp_alpha: expected a number >= 0, got {self.ccp_alpha!r}")
        if not np.isfinite(self.ccp_alpha) or self.ccp_alpha < 0:
            raise GailjaxError(f"ccp_alpha: expected a finite value >= 0, got {self.ccp_alpha}")
        for flag in (*FLAG_FIELDS, "early_stop"):
            if not isinstance(getattr(self, flag), (bool, np.bool_)):
                raise GailjaxError(f"{flag}: expected True or False, got {getattr(self, flag)!r}")
        if self.pairing not in ("state", "next_state"):
            raise GailjaxError(f"pairing: expected 'state' or 'next_state', got {self.pairing!r}")

    @property
    def uses_cost(self) -> bool:
        return self.sample_with_cost or self.discriminate_with_cost

    def expert_capacity(self, max_steps: int) -> int:
        """Room for tau_E at its largest: the initial episodes plus every DAgger step's."""
        extra = self.epochs * self.n_extra_episodes if self.access_to_expert else 0
        return (self.n_expert_episodes + extra) * max_steps

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# the settings every member of a lockstep group shares (they fix shapes and compiled code)
SHARED_FIELDS = (
    "epochs",
    "disc_steps",
    "n_expert_episodes",
    "n_extra_episodes",
    "n_eval_episodes",
    "cost",
    "pairing",
    "generator_chunk",
)
FLAG_FIELDS = (
    "own_generator_trajectories",
    "access_to_expert",
    "sample_with_cost",
    "discriminate_with_cost",
)


class Flags(NamedTuple):
    """The four options of each member of a group, as traced booleans ``[G]``: configurations
    that differ only in options share one compiled program."""

    own_generator: jax.Array
    access: jax.Array
    sample_with_cost: jax.Array
    discriminate_with_cost: jax.Array

    @classmethod
    def of(cls, configs) -> Flags:
        return cls(*(jnp.array([bool(getattr(c, f)) for c in configs]) for f in FLAG_FIELDS))


@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """Static part of a lockstep GAIL epoch: what the compiled programs depend on."""

    disc_steps: int
    n_extra_episodes: int
    cost: str
    pairing: str
    generator_chunk: int
    any_own_generator: bool  # compile the own-rollout generator at all
    any_cost: bool  # compute c(s) at all (it needs the expert's values)
    chunk_rows: int  # discriminator gradient chunk

    @classmethod
    def of(cls, configs, capacity: int) -> GroupSpec:
        first = configs[0]
        return cls(
            disc_steps=first.disc_steps,
            n_extra_episodes=first.n_extra_episodes,
            cost=first.cost,
            pairing=first.pairing,
            generator_chunk=first.generator_chunk,
            any_own_generator=any(c.own_generator_trajectories for c in configs),
            any_cost=any(c.uses_cost for c in configs),
            chunk_rows=disc.chunk_rows_for(capacity),
        )


def disc_input_dim(obs_dim: int) -> int:
    """Discriminator inputs ``[s, a, c]``: the cost column is 0 unless
    ``discriminate_with_cost``, so every run has the same network (and the same initial
    weights for a seed) whatever its options."""
    return obs_dim + 2


def gail(
    env: str | EnvSpec,
    expert: Policy,
    config: GAILConfig = GAILConfig(),
    seed: int = 0,
) -> Extraction:
    """Extract a decision tree from ``expert`` with GAIL (Algorithm 1); deterministic per seed.

    One run is a lockstep group of one: :func:`gail_group` with ``[(config, seed)]``.
    """
    return gail_group(env, expert, [(config, seed)])[0]


def gail_group(
    env: str | EnvSpec,
    expert: Policy,
    members,
    *,
    pad_depth: int | None = None,
) -> list[Extraction]:
    """Run several GAIL configurations in lockstep; one :class:`Extraction` per member.

    ``members`` is a sequence of ``(GAILConfig, seed)``. They must agree on
    :data:`SHARED_FIELDS` (these fix the shapes); depth, pruning, early stopping and the four
    options may differ. Each epoch runs as ONE batched evaluation rollout, ONE jitted
    selection (generator pairs, G discriminators trained side by side, sampling, acceptance)
    and ONE jitted aggregation for the whole group; the host then refits the members' trees.
    Each member uses only its own seed's random keys, so its result does not depend on the
    other members (up to float rounding in batched matrix products). A member that stops
    early is frozen while the others go on. Trees are compiled padded to ``pad_depth``
    (default: the deepest member), so groups of mixed depths share compiled code.
    """
    env = envs_lib.make(env)
    members = [(c, int(s)) for c, s in members]
    configs = [c for c, _ in members]
    _check_group(configs)
    check_expert_for_env(expert, env)
    if any(c.uses_cost for c in configs):
        costs_lib.check_expert_has_values(expert, "sample_with_cost / discriminate_with_cost")
    first = configs[0]
    n_members = len(members)
    pad_depth = max(c.depth for c in configs) if pad_depth is None else int(pad_depth)
    if pad_depth < max(c.depth for c in configs):
        raise GailjaxError(f"pad_depth: {pad_depth} is below the deepest member's depth")
    capacity = max(c.expert_capacity(env.max_steps) for c in configs)
    spec = GroupSpec.of(configs, capacity)
    flags = Flags.of(configs)

    # every key from the member's own seed, through the protocol's streams (none reaches the
    # evaluation or test-set streams); see epoch_keys for the per-epoch ones
    keys = [protocol.algorithm_keys(seed) for _, seed in members]
    # the expert's selection return and the initial expert data depend only on the seed
    expert_stats, initial, initial_returns = {}, {}, {}
    for (_, seed), k in zip(members, keys, strict=True):
        if seed in expert_stats:
            continue
        expert_stats[seed] = evaluate(
            env, expert, jax.random.fold_in(k.selection, 0), first.n_eval_episodes
        )
        traj = rollout(env, expert, k.expert_data, first.n_expert_episodes)
        initial_returns[seed] = np.asarray(traj.returns)
        initial[seed] = append_pairs(
            empty_buffer(capacity, env.obs_dim),
            paired_states(traj, first.pairing),
            traj.actions,
            traj.mask,
        )
    if first.cost == "paper_code" and any(c.uses_cost for c in configs):
        _warn_about_paper_code_costs(expert, initial[members[0][1]], env)
    data = _stack([initial[seed] for _, seed in members])

    member_trees = [
        _starting_tree(env, jax.random.fold_in(k.algorithm, 0), c, seed)
        for (c, seed), k in zip(members, keys, strict=True)
    ]
    padded = [trees.compile_tree(t, pad_depth) for t in member_trees]
    disc_state = _stack(
        [disc.init(jax.random.fold_in(k.algorithm, 1), disc_input_dim(env.obs_dim)) for k in keys]
    )

    candidates: list[list[Candidate]] = [[] for _ in members]
    history: list[list[dict]] = [[] for _ in members]
    stopped = [False] * n_members
    labels = ["start"] * n_members
    for epoch in range(1, first.epochs + 1):
        epoch_keys = _epoch_keys(keys, epoch)
        arrays = _stack(padded)
        returns = np.asarray(
            _tree_returns_jit(env, arrays, epoch_keys.selection, first.n_eval_episodes)
        )
        for m, (config, _) in enumerate(members):
            if stopped[m]:
                continue
            stats = return_stats(returns[m])
            candidates[m].append(_candidate(labels[m], member_trees[m], config, stats))
            target = expert_stats[members[m][1]]
            if config.early_stop and stats.mean >= target.mean and stats.std <= target.std:
                stopped[m] = True
        active_list = [not s for s in stopped]
        if not any(active_list):
            break
        active = jnp.array(active_list)
        disc_state, pool_states, pool_actions, keep, info = _select_group_jit(
            env,
            expert,
            arrays,
            disc_state,
            data,
            epoch_keys.generator,
            epoch_keys.internal,
            flags,
            active,
            spec,
        )
        keep, pool_states, pool_actions = map(np.asarray, (keep, pool_states, pool_actions))
        info = {k: np.asarray(v) for k, v in info.items()}
        counts = np.asarray(data.count)
        for m, (config, seed) in enumerate(members):
            if not active_list[m]:
                continue
            history[m].append(
                {
                    "epoch": epoch,
                    "reward_before": candidates[m][-1].reward.mean,
                    "n_expert_pairs": int(counts[m]),
                    "n_kept": int(keep[m].sum()),
                    **{k: v[m].item() for k, v in info.items()},
                }
            )
            if keep[m].any():
                member_trees[m] = trees.fit(
                    pool_states[m][keep[m]],
                    pool_actions[m][keep[m]],
                    max_depth=config.depth,
                    ccp_alpha=config.ccp_alpha,
                    random_state=seed,
                )
                padded[m] = trees.compile_tree(member_trees[m], pad_depth)
            labels[m] = f"epoch {epoch}"
        grow = flags.access & active
        if bool(grow.any()):
            data, unlabelled = _aggregate_group_jit(
                env,
                expert,
                _stack(padded),
                data,
                epoch_keys.aggregate,
                grow,
                spec,
            )
            if int(unlabelled):
                raise GailjaxError(nonfinite_message(expert, int(unlabelled)))

    if not all(stopped):
        final_keys = _epoch_keys(keys, first.epochs + 1).selection
        returns = np.asarray(
            _tree_returns_jit(env, _stack(padded), final_keys, first.n_eval_episodes)
        )
        for m, (config, _) in enumerate(members):
            if not stopped[m]:
                stats = return_stats(returns[m])
                candidates[m].append(_candidate(labels[m], member_trees[m], config, stats))

    data_host = jax.tree.map(np.asarray, data)
    results = []
    for m, (config, seed) in enumerate(members):
        member_data = PairBuffer(
            data_host.states[m], data_host.actions[m], data_host.count[m]
        ).to_dataset()
        results.append(
            extraction_from_candidates(
                "gail",
                env.name,
                candidates[m],
                config={
                    **config.to_dict(),
                    "seed": seed,
                    "stopped_early": stopped[m],
                    # the early stop's target: the expert's return on selection episodes
                    "expert_selection_reward": expert_stats[seed].to_dict(),
                },
                expert_data=member_data,
                history=history[m],
                expert_data_returns=initial_returns[seed],
            )
        )
    return results


class EpochKeys(NamedTuple):
    """One epoch's keys, ``[G]`` stacked over members, each from the member's own streams."""

    selection: jax.Array  # the candidate's evaluation episodes (Follow-The-Leader, early stop)
    generator: jax.Array  # the tree's own rollouts for tau_G (training stream)
    aggregate: jax.Array  # the DAgger step's rollouts (training stream)
    internal: jax.Array  # dropout, cost draws, acceptance coins (algorithm stream)


def _epoch_keys(keys, epoch: int) -> EpochKeys:
    def stack(make):
        return jnp.stack([jax.random.fold_in(make(k), epoch) for k in keys])

    return EpochKeys(
        selection=stack(lambda k: k.selection),
        generator=stack(lambda k: jax.random.fold_in(k.training, 0)),
        aggregate=stack(lambda k: jax.random.fold_in(k.training, 1)),
        internal=stack(lambda k: jax.random.fold_in(k.algorithm, 2)),
    )


def _check_group(configs) -> None:
    if not configs:
        raise GailjaxError("members: expected at least one (GAILConfig, seed) pair, got none")
    for c in configs:
        if not isinstance(c, GAILConfig):
            raise GailjaxTypeError(f"config: expected a GAILConfig, got {type(c).__name__}")
    for field in SHARED_FIELDS:
        values = {getattr(c, field) for c in configs}
        if len(values) > 1:
            raise GailjaxError(
                f"members: a lockstep group must share {field!r}, got {sorted(values, key=str)}; "
                "run configurations that differ in it as separate groups"
            )


def _candidate(label, tree, config: GAILConfig, stats) -> Candidate:
    return Candidate(
        label=label, tree=tree, arrays=trees.compile_tree(tree, config.depth), reward=stats
    )


def _stack(items):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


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


def _tree_returns(env, arrays, keys, n_episodes: int):
    """Episode returns ``[G, n_episodes]`` of G stacked trees: one batched rollout."""

    def returns(tree_arrays, key):
        return rollout_batch(env, trees.as_policy(tree_arrays), key, n_episodes).returns

    return jax.vmap(returns)(arrays, keys)


_tree_returns_jit = jax.jit(_tree_returns, static_argnames=("n_episodes",))


def _features(expert, states, actions, with_cost, spec: GroupSpec):
    """Discriminator inputs ``[s, a, c]``, the action as its integer index; ``c = c(s)`` where
    ``with_cost`` (a traced bool), else 0."""
    if spec.any_cost:
        c = costs_lib.action_costs(expert, states, spec.cost)
        cost = jnp.where(with_cost, c, 0.0)
    else:
        cost = jnp.zeros(states.shape[0], jnp.float32)
    parts = [states, actions[:, None].astype(jnp.float32), cost[:, None]]
    return jnp.concatenate(parts, axis=1)


def _generator_pairs(env, arrays, data: PairBuffer, key, own_generator, spec: GroupSpec):
    """tau_G: T's own rollouts until N pairs (episode after episode) where ``own_generator``,
    else ``(s, T(s))`` on the states of tau_E."""
    on_expert_states = trees.predict_batch(arrays, data.states)
    if not spec.any_own_generator:
        return data.states, on_expert_states
    tree_policy = trees.as_policy(arrays)

    def collecting(carry):
        buffer, _ = carry
        return own_generator & (buffer.count < data.count)

    def collect(carry):
        buffer, key_loop = carry
        key_loop, key_roll = jax.random.split(key_loop)
        traj = rollout_batch(env, tree_policy, key_roll, spec.generator_chunk)
        states = paired_states(traj, spec.pairing)
        return append_pairs(buffer, states, traj.actions, traj.mask), key_loop

    buffer, _ = jax.lax.while_loop(
        collecting, collect, (empty_buffer(data.capacity, env.obs_dim), key)
    )
    states = jnp.where(own_generator, buffer.states, data.states)
    return states, jnp.where(own_generator, buffer.actions, on_expert_states)


def _prepare(env, expert, arrays, data: PairBuffer, key, flags: Flags, spec: GroupSpec):
    """Step 2 for one member: generator pairs and both sides' discriminator inputs."""
    n = data.count
    n_val = (n // 5).astype(jnp.int32)  # floor(0.2 N): held out, only reported
    rows = jnp.arange(data.capacity)
    valid = rows < n
    gen_states, gen_actions = _generator_pairs(env, arrays, data, key, flags.own_generator, spec)
    expert_x = _features(expert, data.states, data.actions, flags.discriminate_with_cost, spec)
    gen_x = _features(expert, gen_states, gen_actions, flags.discriminate_with_cost, spec)
    train_rows = valid & (rows >= n_val)
    val_rows = valid & (rows < n_val)
    return gen_states, gen_actions, expert_x, gen_x, train_rows, val_rows


def _accept(expert, params, data, gen, key, sample_with_cost, spec: GroupSpec):
    """Step 4 for one member: the pool, cost sampling, and acceptance with probability D(x)."""
    gen_states, gen_actions, expert_x, gen_x, _, val_rows = gen
    key_draw, key_expert, key_gen, key_drawn = jax.random.split(key, 4)
    n = data.count
    rows = jnp.arange(data.capacity)
    valid = rows < n
    # acceptance coins by row (counter-based): the same for a run in any buffer size
    coins = jnp.concatenate([uniform_at(key_expert, rows), uniform_at(key_gen, rows)])
    pool_states = jnp.concatenate([data.states, gen_states])
    pool_actions = jnp.concatenate([data.actions, gen_actions])
    pool_x = jnp.concatenate([expert_x, gen_x])
    pool_valid = jnp.concatenate([valid, valid])
    if spec.any_cost:
        weights = costs_lib.sampling_weights(
            costs_lib.action_costs(expert, pool_states, spec.cost), pool_valid
        )
        draws = costs_lib.draw_with_replacement(key_draw, weights, pool_states.shape[0])
        pool_states = jnp.where(sample_with_cost, pool_states[draws], pool_states)
        pool_actions = jnp.where(sample_with_cost, pool_actions[draws], pool_actions)
        pool_x = jnp.where(sample_with_cost, pool_x[draws], pool_x)
        draw_index = jnp.arange(pool_states.shape[0])
        pool_valid = jnp.where(sample_with_cost, draw_index < 2 * n, pool_valid)  # 2N draws
        coins = jnp.where(sample_with_cost, uniform_at(key_drawn, draw_index), coins)
    p_expert = disc.prob_expert(params, pool_x)
    keep = pool_valid & (coins < p_expert)

    p_e = disc.prob_expert(params, expert_x)
    p_g = disc.prob_expert(params, gen_x)
    w = val_rows.astype(jnp.float32)
    correct = jnp.sum(w * (p_e > 0.5)) + jnp.sum(w * (p_g < 0.5))
    info = {
        "disc_heldout_accuracy": correct / jnp.maximum(2 * w.sum(), 1.0),
        "mean_p_expert": jnp.sum(p_expert * pool_valid) / jnp.maximum(pool_valid.sum(), 1),
    }
    return pool_states, pool_actions, keep, info


def _select_group(
    env, expert, arrays, disc_state, data, key_gen, key_internal, flags, active, spec: GroupSpec
):
    """Steps 2-4 for a whole group: generator pairs, G discriminators trained side by side,
    cost sampling, acceptance. Members not ``active`` (stopped early) keep their state."""
    split = jax.vmap(lambda k: jax.random.split(k, 2))(key_internal)
    key_train, key_accept = split[:, 0], split[:, 1]
    gen = jax.vmap(lambda a, d, k, f: _prepare(env, expert, a, d, k, f, spec))(
        arrays, data, key_gen, flags
    )
    _, _, expert_x, gen_x, train_rows, _ = gen
    train_rows = train_rows & active[:, None]
    trained, disc_metrics = disc.train_group(
        disc_state,
        expert_x,
        train_rows,
        gen_x,
        train_rows,
        key_train,
        spec.disc_steps,
        spec.chunk_rows,
    )
    disc_state = _where_member(active, trained, disc_state)
    pool_states, pool_actions, keep, info = jax.vmap(
        lambda p, d, g, k, s: _accept(expert, p, d, g, k, s, spec)
    )(disc_state.params, data, gen, key_accept, flags.sample_with_cost)
    info = {
        "disc_loss_first": disc_metrics.loss_first,
        "disc_loss_last": disc_metrics.loss_last,
        "disc_train_accuracy": disc_metrics.accuracy,
        "disc_train_rows": 2 * train_rows.sum(1),  # expert + generator rows per step
        **info,
    }
    return disc_state, pool_states, pool_actions, keep & active[:, None], info


def _where_member(which, new, old):
    """Per member (leading axis): ``new`` where ``which``, else ``old``."""

    def pick(a, b):
        return jnp.where(which.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def _aggregate(env, expert, arrays, data: PairBuffer, key, spec: GroupSpec) -> PairBuffer:
    """Step 6: every state the tree visits in ``n_extra_episodes``, labelled by the expert.

    The expert labels the state the pair stores: ``(s_t, E(s_t))``, or with
    ``pairing="next_state"`` ``(s_{t+1}, E(s_{t+1}))`` as the original code relabels its
    (shifted) stored states."""
    traj = rollout_batch(env, trees.as_policy(arrays), key, spec.n_extra_episodes)
    states = paired_states(traj, spec.pairing)
    labels = policy_actions(expert, states.reshape(-1, env.obs_dim), key)
    labels = labels.reshape(traj.actions.shape)
    unlabelled = jnp.sum((labels == NONFINITE_ACTION) & traj.mask)  # the expert's NaN or inf
    return append_pairs(data, states, labels, traj.mask), unlabelled


def _aggregate_group(env, expert, arrays, data, keys, grow, spec: GroupSpec):
    """Step 6 for the members where ``grow`` (access to the expert, still running)."""
    grown, unlabelled = jax.vmap(lambda a, d, k: _aggregate(env, expert, a, d, k, spec))(
        arrays, data, keys
    )
    return _where_member(grow, grown, data), jnp.sum(jnp.where(grow, unlabelled, 0))


_select_group_jit = jax.jit(_select_group, static_argnames=("spec",))
_aggregate_group_jit = jax.jit(_aggregate_group, static_argnames=("spec",))


def _warn_about_paper_code_costs(expert, data: PairBuffer, env: EnvSpec) -> None:
    c = np.asarray(costs_lib.action_costs(expert, data.states, "paper_code"))[: int(data.count)]
    bad = ~np.isfinite(c)
    if bad.any():
        warnings.warn(
            f"cost='paper_code' is not finite on {bad.mean():.0%} of {env.name}'s expert "
            "states (the Q-values sum to 0 there); as sampling weights those states get 0, "
            "and if all do, sampling is uniform. cost='viper' (max Q - min Q) has no such "
            "problem.",
            stacklevel=3,
        )
