"""GAIL's epoch, step by step, for a lockstep group (G configurations in one compiled
program): the static :class:`GroupStatics`, the discriminator's inputs, the generator pairs, the
acceptance (``sample_with_cost``), the selection and the aggregation. :mod:`gailjax.algorithms.gail`
runs them, epoch after epoch (``Run`` and ``Group``)."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from gailjax import costs as costs_lib
from gailjax import discriminator as disc
from gailjax import host, trees
from gailjax.algorithms.base import (
    tree_policy,
)
from gailjax.hashing import uniform_at
from gailjax.metrics import policy_actions
from gailjax.rollout import (
    PairBuffer,
    append_pairs,
    empty_buffer,
    paired_states,
    rollout_batch,
)
from gailjax.settings import FLAG_FIELDS, GAILOptions
from gailjax.spaces import INDEX


class Flags(GAILOptions):
    """The four options of each member of a group (:class:`~gailjax.settings.GAILOptions`),
    as traced booleans ``[G]``: configurations that differ only in options share one compiled
    program."""

    __slots__ = ()

    @classmethod
    def of(cls, configs) -> Flags:
        return cls(*(jnp.array([bool(getattr(c, f)) for c in configs]) for f in FLAG_FIELDS))


@dataclasses.dataclass(frozen=True)
class GroupStatics:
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
    def of(cls, configs, capacity: int) -> GroupStatics:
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


def discriminator_inputs(
    expert, states, actions, with_cost, statics: GroupStatics, space=None, costs=None
):
    """Discriminator inputs ``[s, a, c]``: ``a`` as the action space encodes it
    (:meth:`~gailjax.spaces.Discrete.encode`: an index as a float, a box's dimensions each
    scaled to [-1, 1]; ``space`` None: an index), ``c = c(s)`` where ``with_cost`` (a traced
    bool), else 0. ``costs``: c(s) of the rows if already computed (:func:`generate` computes
    them once, for the rows in use)."""
    if statics.any_cost:
        c = costs_lib.action_costs(expert, states, statics.cost) if costs is None else costs
        cost = jnp.where(with_cost, c, 0.0)
    else:
        cost = jnp.zeros(states.shape[0], jnp.float32)
    action_columns = (INDEX if space is None else space).encode(actions)
    parts = [states, action_columns, cost[:, None]]
    return jnp.concatenate(parts, axis=1)


def generator_pairs(
    env, arrays, data: PairBuffer, key, own_generator, statics: GroupStatics, collected=None
):
    """tau_G: T's own rollouts until N pairs (episode after episode) where ``own_generator``,
    else ``(s, T(s))`` on the states of tau_E. ``collected``: T's own pairs, already collected
    (on the host, :func:`collect_on_host`), instead of the rollouts here."""
    on_expert_states = trees.predict_batch(arrays, data.states)
    on_expert_states = env.action_space.clip(on_expert_states)  # as its policy takes it
    if not statics.any_own_generator:
        return data.states, on_expert_states
    if collected is not None:
        states = jnp.where(own_generator, collected.states, data.states)
        return states, jnp.where(own_generator, collected.actions, on_expert_states)
    acting = tree_policy(env, arrays)

    def collecting(carry):
        buffer, _ = carry
        return own_generator & (buffer.count < data.count)

    def collect(carry):
        buffer, key_loop = carry
        key_loop, key_roll = jax.random.split(key_loop)
        traj = rollout_batch(env, acting, key_roll, statics.generator_chunk)
        states = paired_states(traj, statics.pairing)
        return append_pairs(buffer, states, traj.actions, traj.mask), key_loop

    buffer, _ = jax.lax.while_loop(
        collecting,
        collect,
        (
            empty_buffer(
                data.capacity, env.obs_dim, env.action_space.shape, env.action_space.dtype
            ),
            key,
        ),
    )
    states = jnp.where(own_generator, buffer.states, data.states)
    return states, jnp.where(own_generator, buffer.actions, on_expert_states)


def collect_on_host(env, arrays, data: PairBuffer, key, own_generator: bool, statics: GroupStatics):
    """:func:`generator_pairs`' loop for a host env, one member: chunks of the tree's own
    episodes, stepped on the host, drawn with the same keys, until N pairs."""
    buffer = empty_buffer(
        data.capacity, env.obs_dim, env.action_space.shape, env.action_space.dtype
    )
    acting = tree_policy(env, arrays)
    while own_generator and int(buffer.count) < int(data.count):
        key, key_roll = jax.random.split(key)
        traj = host.rollout(env, acting, key_roll, statics.generator_chunk)
        buffer = _append_jit(buffer, paired_states(traj, statics.pairing), traj.actions, traj.mask)
    return buffer


_append_jit = jax.jit(append_pairs)


class Generated(NamedTuple):
    """Step 2 of one member: tau_G and both sides' discriminator inputs, rows ``[C, ...]``."""

    states: jax.Array  # tau_G's states
    actions: jax.Array  # tau_G's actions (the tree's)
    expert_x: jax.Array  # discriminator inputs [s, a, c] of tau_E
    gen_x: jax.Array  # discriminator inputs of tau_G
    train_rows: jax.Array  # rows the discriminator trains on (valid, past the held-out 20%)
    val_rows: jax.Array  # the held-out first 20% of valid rows (only reported)
    expert_costs: jax.Array | None  # c(s) of tau_E's valid rows (0 past them); None: no costs
    gen_costs: jax.Array | None  # c(s) of tau_G's valid rows


def generate(
    env, expert, arrays, data: PairBuffer, key, flags: Flags, statics: GroupStatics, collected=None
):
    """Step 2 for one member: generator pairs and both sides' discriminator inputs
    (``collected``: see :func:`generator_pairs`)."""
    n = data.count
    n_val = (n // 5).astype(jnp.int32)  # floor(0.2 N): held out, only reported
    rows = jnp.arange(data.capacity)
    valid = rows < n
    gen_states, gen_actions = generator_pairs(
        env, arrays, data, key, flags.own_generator_trajectories, statics, collected
    )
    with_cost = flags.discriminate_with_cost
    space = env.action_space
    expert_c = gen_c = None
    if statics.any_cost:  # once per epoch, for the valid rows only (both sides have n)
        expert_c = costs_lib.action_costs_of_rows(expert, data.states, n, statics.cost)
        gen_c = costs_lib.action_costs_of_rows(expert, gen_states, n, statics.cost)
    return Generated(
        states=gen_states,
        actions=gen_actions,
        expert_x=discriminator_inputs(
            expert, data.states, data.actions, with_cost, statics, space, expert_c
        ),
        gen_x=discriminator_inputs(
            expert, gen_states, gen_actions, with_cost, statics, space, gen_c
        ),
        train_rows=valid & (rows >= n_val),
        val_rows=valid & (rows < n_val),
        expert_costs=expert_c,
        gen_costs=gen_c,
    )


def accept(params, data, gen: Generated, key, sample_with_cost, statics: GroupStatics):
    """Step 4 for one member: the pool, cost sampling, and acceptance with probability D(x).

    D and c(s) are computed once, on the valid rows of tau_E and tau_G; a drawn pool row
    takes the values of the row it was drawn from. The info's accuracies come from the same
    D: on the held-out rows, and on the rows the discriminator was trained on."""
    key_draw, key_expert, key_gen, key_drawn = jax.random.split(key, 4)
    n = data.count
    rows = jnp.arange(data.capacity)
    valid = rows < n
    p_e = disc.prob_expert_of_rows(params, gen.expert_x, n)
    p_g = disc.prob_expert_of_rows(params, gen.gen_x, n)
    # acceptance coins by row (counter-based): the same for a run in any buffer size
    coins = jnp.concatenate([uniform_at(key_expert, rows), uniform_at(key_gen, rows)])
    pool_states = jnp.concatenate([data.states, gen.states])
    pool_actions = jnp.concatenate([data.actions, gen.actions])
    p_expert = jnp.concatenate([p_e, p_g])
    pool_valid = jnp.concatenate([valid, valid])
    if statics.any_cost:
        pool_costs = jnp.concatenate([gen.expert_costs, gen.gen_costs])  # valid rows' c(s)
        weights = costs_lib.sampling_weights(pool_costs, pool_valid)
        draws = costs_lib.draw_with_replacement(key_draw, weights, pool_states.shape[0])
        pool_states = jnp.where(sample_with_cost, pool_states[draws], pool_states)
        pool_actions = jnp.where(sample_with_cost, pool_actions[draws], pool_actions)
        p_expert = jnp.where(sample_with_cost, p_expert[draws], p_expert)
        draw_index = jnp.arange(pool_states.shape[0])
        pool_valid = jnp.where(sample_with_cost, draw_index < 2 * n, pool_valid)  # 2N draws
        coins = jnp.where(sample_with_cost, uniform_at(key_drawn, draw_index), coins)
    keep = pool_valid & (coins < p_expert)

    w = gen.val_rows.astype(jnp.float32)
    correct = jnp.sum(w * (p_e > 0.5)) + jnp.sum(w * (p_g < 0.5))
    trained_on = gen.train_rows.astype(jnp.float32)
    info = {
        "disc_train_accuracy": disc.accuracy(p_e, p_g, trained_on, trained_on),
        "disc_heldout_accuracy": correct / jnp.maximum(2 * w.sum(), 1.0),
        "mean_p_expert": jnp.sum(p_expert * pool_valid) / jnp.maximum(pool_valid.sum(), 1),
    }
    return pool_states, pool_actions, keep, info


def _train_and_accept_group(
    env,
    expert,
    arrays,
    disc_state,
    data,
    key_gen,
    key_internal,
    flags,
    active,
    statics: GroupStatics,
    collected=None,
):
    """Steps 2-4 for a whole group: generator pairs, G discriminators trained side by side,
    cost sampling, acceptance. Members not ``active`` (stopped early) keep their state.
    ``collected`` (a host env): each member's own generator pairs, ``[G, ...]``."""
    # every member's inputs carry the group axis first (trace-time check)
    chex.assert_tree_shape_prefix(
        (arrays, disc_state, data, key_gen, key_internal, flags, active), active.shape
    )
    split = jax.vmap(lambda k: jax.random.split(k, 2))(key_internal)
    key_train, key_accept = split[:, 0], split[:, 1]
    gen = jax.vmap(lambda a, d, k, f, c: generate(env, expert, a, d, k, f, statics, c))(
        arrays, data, key_gen, flags, collected
    )
    train_rows = gen.train_rows & active[:, None]
    trained, disc_metrics = disc.train_group(
        disc_state,
        gen.expert_x,
        train_rows,
        gen.gen_x,
        train_rows,
        key_train,
        statics.disc_steps,
        statics.chunk_rows,
        with_accuracy=False,  # accept's D gives it: D once on the rows in use
    )
    disc_state = _where_member(active, trained, disc_state)
    pool_states, pool_actions, keep, info = jax.vmap(
        lambda p, d, g, k, s: accept(p, d, g, k, s, statics)
    )(disc_state.params, data, gen, key_accept, flags.sample_with_cost)
    info = {
        "disc_loss_first": disc_metrics.loss_first,
        "disc_loss_last": disc_metrics.loss_last,
        "disc_train_accuracy": info.pop("disc_train_accuracy"),  # a stopped member's: unused
        "disc_train_rows": 2 * train_rows.sum(1),  # expert + generator rows per step
        **info,
    }
    return disc_state, pool_states, pool_actions, keep & active[:, None], info


def _where_member(which, new, old):
    """Per member (leading axis): ``new`` where ``which``, else ``old``."""

    def pick(a, b):
        return jnp.where(which.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def _aggregate(
    env, expert, arrays, data: PairBuffer, key, statics: GroupStatics, traj=None
) -> PairBuffer:
    """Step 6: every state the tree visits in ``n_extra_episodes``, labelled by the expert.

    The expert labels the state the pair stores: ``(s_t, E(s_t))``, or with
    ``pairing="next_state"`` ``(s_{t+1}, E(s_{t+1}))`` as the original code relabels its
    (shifted) stored states. ``traj``: those episodes, already stepped (a host env)."""
    if traj is None:
        traj = rollout_batch(env, tree_policy(env, arrays), key, statics.n_extra_episodes)
    states = paired_states(traj, statics.pairing)
    labels = policy_actions(expert, states.reshape(-1, env.obs_dim), key, env.action_space)
    labels = labels.reshape(traj.actions.shape)
    unlabelled = jnp.sum(env.action_space.missing(labels) & traj.mask)  # NaN or inf
    return append_pairs(data, states, labels, traj.mask), unlabelled


def _aggregate_group(env, expert, arrays, data, keys, grow, statics: GroupStatics, trajs=None):
    """Step 6 for the members where ``grow`` (access to the expert, still running);
    ``trajs`` (a host env): each member's episodes, ``[G, ...]``."""
    grown, unlabelled = jax.vmap(lambda a, d, k, t: _aggregate(env, expert, a, d, k, statics, t))(
        arrays, data, keys, trajs
    )
    return _where_member(grow, grown, data), jnp.sum(jnp.where(grow, unlabelled, 0))


train_and_accept_group = jax.jit(_train_and_accept_group, static_argnames=("statics",))
train_and_accept_group.__doc__ = _train_and_accept_group.__doc__
aggregate_group = jax.jit(_aggregate_group, static_argnames=("statics",))
aggregate_group.__doc__ = _aggregate_group.__doc__
