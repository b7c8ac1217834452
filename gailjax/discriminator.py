"""The GAIL discriminator: a small flax MLP trained full-batch with Adam inside one ``lax.scan``.

Architecture (the paper's section 6.3, as its code builds it)::

    Dense(32, relu) -> Dense(32) -> LeakyReLU(0.05) -> Dropout(0.2) -> Dense(1, sigmoid)

``D(x)`` is the probability that ``x = [state, action (, cost)]`` comes from the expert. The loss
is binary cross-entropy with expert rows labelled 1 and generator rows labelled 0:

    L = mean_{x in expert} -log D(x)  +  mean_{x in generator} -log(1 - D(x))

computed on logits (``optax.sigmoid_binary_cross_entropy``) for stability. Padded rows carry a
mask and count for nothing, so a data set growing inside a fixed-size buffer never recompiles.
Dropout is active only in training. Pure functions: :func:`init`, :func:`train`,
:func:`prob_expert`.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from gailjax.hashing import hash_bits
from gailjax.rows import over_rows, rows_in_use

LEARNING_RATE = 1e-3


class DiscriminatorNet(nn.Module):
    hidden: int = 32
    leaky_slope: float = 0.05

    @nn.compact
    def __call__(self, x: jax.Array, dropout_keep: jax.Array | None = None) -> jax.Array:
        """Logit of ``D(x)`` for one row or a batch. ``dropout_keep`` (bool, the shape of the
        hidden layer) applies inverted dropout, as ``Dropout(0.2)`` does in training."""
        x = nn.relu(nn.Dense(self.hidden)(x))
        x = nn.leaky_relu(nn.Dense(self.hidden)(x), negative_slope=self.leaky_slope)
        if dropout_keep is not None:
            x = jnp.where(dropout_keep, x / (1.0 - DROPOUT_RATE), 0.0)
        return nn.Dense(1)(x)[..., 0]


DROPOUT_RATE = 0.2
NET = DiscriminatorNet()
OPTIMIZER = optax.adam(LEARNING_RATE)
# Rows per gradient chunk: the cost of a training step follows the valid rows, not the buffer.
# Long chunks (fewer, larger matmuls) while they fit, then 256-row ones, then 64-row ones for
# the rest: one loop and one compiled copy of the gradient per size (a copy per tail size, as
# a switch over sized tails had, compiles the gradient once per tail: seconds per program).
CHUNK_ROWS = 256
LONG_CHUNK_ROWS = 2048
ROW_ALIGN = 64  # the smallest chunk; leading rows no member trains on are skipped in these


class DiscState(NamedTuple):
    params: Any
    opt_state: Any


class DiscMetrics(NamedTuple):
    loss_first: jax.Array  # training loss at the first step
    loss_last: jax.Array  # training loss at the last step
    accuracy: jax.Array | None  # on the training rows (:func:`accuracy`); None if not asked for


@functools.partial(jax.jit, static_argnums=1)
def init(key: jax.Array, input_dim: int) -> DiscState:
    """A fresh discriminator for inputs of ``input_dim`` features; jitted (one compiled
    program, cacheable, instead of a dozen eager operations each compiled on its own, ~3.7 s
    per process under load), with bit-identical weights."""
    params = NET.init(key, jnp.zeros((1, input_dim), jnp.float32))
    return DiscState(params=params, opt_state=OPTIMIZER.init(params))


def dropout_keep_mask(seed: jax.Array, first_row: jax.Array, shape: tuple[int, int]) -> jax.Array:
    """Bernoulli(0.8) keep-mask for rows ``first_row ..`` of a hidden layer; jittable.

    A counter-based hash (murmur3's 32-bit finaliser over (row, unit pair) mixed with the seed)
    instead of threefry: dropout needs independent-looking coin flips, not cryptographic
    strength, and threefry for every hidden unit of every row at every step cost three
    quarters of the discriminator's training time. Each 32-bit hash gives two units a 16-bit
    uniform each, kept iff >= 13107 (P(keep) = 52429/65536 = 0.800003). ``seed`` is
    ``uint32[2]``, fresh each step. ``shape[1]`` must be even.
    """
    half = shape[1] // 2
    rows = (first_row.astype(jnp.uint32) + jnp.arange(shape[0], dtype=jnp.uint32))[:, None]
    counter = rows * jnp.uint32(half) + jnp.arange(half, dtype=jnp.uint32)[None, :]
    bits = hash_bits(seed, counter)
    halves = jnp.concatenate([bits & jnp.uint32(0xFFFF), bits >> 16], axis=1)
    return halves >= jnp.uint32(int(round(DROPOUT_RATE * 2**16)))


def bce_loss(params, expert_x, expert_mask, gen_x, gen_mask, key) -> jax.Array:
    """The masked BCE above on the whole batch, with dropout drawn from ``key`` (reference
    implementation; :func:`train` computes the same gradient chunk by chunk)."""
    seeds = jax.random.bits(key, (2, 2), jnp.uint32)
    return _chunk_loss(
        params,
        expert_x,
        expert_mask,
        gen_x,
        gen_mask,
        seeds,
        jnp.int32(0),
        jnp.maximum(expert_mask.sum(), 1),
        jnp.maximum(gen_mask.sum(), 1),
    )


def _chunk_loss(params, expert_x, expert_mask, gen_x, gen_mask, seeds, first_row, n_e, n_g):
    # expert and generator rows through the network as ONE batch: half the matmul calls
    rows = expert_x.shape[0]
    hidden = (rows, NET.hidden)
    keep = jnp.concatenate(
        [
            dropout_keep_mask(seeds[0], first_row, hidden),
            dropout_keep_mask(seeds[1], first_row, hidden),
        ]
    )
    logits = NET.apply(params, jnp.concatenate([expert_x, gen_x]), keep)
    labels = jnp.concatenate([jnp.ones(rows), jnp.zeros(rows)])
    weights = jnp.concatenate([expert_mask / n_e, gen_mask / n_g])
    return jnp.sum(optax.sigmoid_binary_cross_entropy(logits, labels) * weights)


def chunk_rows_for(capacity: int) -> int:
    """Rows per long gradient chunk for buffers of ``capacity`` rows: 2048 (on CPU, fewer and
    larger matrix products run faster per row; much larger ones fall out of cache), or the
    buffer rounded up to 256 rows if smaller."""
    return min(LONG_CHUNK_ROWS, -(-capacity // CHUNK_ROWS) * CHUNK_ROWS)


def train(
    state: DiscState,
    expert_x: jax.Array,
    expert_mask: jax.Array,
    gen_x: jax.Array,
    gen_mask: jax.Array,
    key: jax.Array,
    steps: int,
    chunk_rows: int | None = None,
    with_accuracy: bool = True,
) -> tuple[DiscState, DiscMetrics]:
    """``steps`` full-batch Adam steps for ONE discriminator; :func:`train_group` with G = 1."""
    expand = functools.partial(jax.tree.map, lambda a: a[None])
    state_g, metrics = train_group(
        expand(state),
        expert_x[None],
        expert_mask[None],
        gen_x[None],
        gen_mask[None],
        key[None],
        steps,
        chunk_rows,
        with_accuracy,
    )
    return jax.tree.map(lambda a: a[0], state_g), jax.tree.map(lambda a: a[0], metrics)


class ChunkPlan(NamedTuple):
    """Which rows one training step visits: for each chunk size ``sizes[i]`` (largest first),
    ``counts[i]`` chunks from row ``starts[i]``."""

    sizes: tuple[int, ...]
    counts: tuple[jax.Array, ...]
    starts: tuple[jax.Array, ...]


def chunk_sizes(long: int) -> tuple[int, ...]:
    """The chunk sizes of a step with long chunks of ``long`` rows, largest first."""
    return (long,) + tuple(size for size in (CHUNK_ROWS, ROW_ALIGN) if size < long)


def _chunk_plan(expert_w, gen_w, long: int) -> ChunkPlan:
    """The rows from the group's first to its last valid one, as chunks of each size."""
    total = expert_w.shape[1]
    any_valid = (expert_w > 0) | (gen_w > 0)
    index = jnp.arange(total)[None, :]
    needed = 1 + jnp.max(jnp.where(any_valid, index, -1))
    # skip leading rows no member trains on (GAIL's held-out 20%), in whole units
    first = jnp.min(jnp.where(any_valid, index, total)) // ROW_ALIGN * ROW_ALIGN
    rest = jnp.maximum(needed - first, 0)
    # as many chunks of each size as fit, largest first; the smallest covers what is left
    sizes, counts, starts = chunk_sizes(long), [], []
    for i, size in enumerate(sizes):
        count = rest // size if i < len(sizes) - 1 else -(-rest // size)
        counts.append(count)
        starts.append(first)
        first, rest = first + count * size, rest - count * size
    return ChunkPlan(sizes, tuple(counts), tuple(starts))


def train_group(
    state: DiscState,
    expert_x: jax.Array,
    expert_mask: jax.Array,
    gen_x: jax.Array,
    gen_mask: jax.Array,
    key: jax.Array,
    steps: int,
    chunk_rows: int | None = None,
    with_accuracy: bool = True,
) -> tuple[DiscState, DiscMetrics]:
    """``steps`` full-batch Adam steps for G independent discriminators in lockstep; jittable
    with ``steps``, ``chunk_rows`` and ``with_accuracy`` static.

    Everything carries a leading group axis: ``state`` (stacked pytrees), ``expert_x`` and
    ``gen_x`` ``[G, R, d]``, the masks ``[G, R]`` and ``key`` ``[G]``. Discriminator ``g`` sees
    only its own rows and keys, so its result does not depend on the others.

    Each step's gradient is the exact full-batch gradient, summed over chunks: as many of
    ``chunk_rows`` rows (default :func:`chunk_rows_for` the buffer) as fit, then of
    :data:`CHUNK_ROWS` rows, then of :data:`ROW_ALIGN` rows for the rest
    (:func:`chunk_sizes`): one loop per size, so the gradient is compiled at most three
    times. Only rows from the group's first to its last valid row are visited (dynamic trip
    counts, shared by the group), so a half-empty buffer costs about half as much, with no
    recompilation. Rows outside a member's own valid rows add exact zeros.

    The metrics' accuracy (:func:`accuracy` on the training rows, after the last step) needs D
    on every row in use; ``with_accuracy=False`` leaves it out (``None``) for a caller that
    computes D on those rows anyway (GAIL's acceptance step), which saves computing D twice
    and compiling it twice. Long because the scanned Adam step is a closure over the group's
    arrays, kept beside the code that shapes them.
    """
    # the shapes this docstring promises, checked once at trace time (free at run time)
    chex.assert_rank([expert_x, gen_x, expert_mask, gen_mask, key], [3, 3, 2, 2, 1])
    chex.assert_equal_shape([expert_x, gen_x])
    chex.assert_equal_shape([expert_mask, gen_mask, expert_x[..., 0]])
    chex.assert_tree_shape_prefix((state, key), expert_x.shape[:1])
    n_group, rows = expert_x.shape[:2]
    long = chunk_rows_for(rows) if chunk_rows is None else int(chunk_rows)
    pad = -(-rows // long) * long - rows + long  # room for a last chunk past the data

    def padded(a):
        return jnp.pad(a, [(0, 0), (0, pad)] + [(0, 0)] * (a.ndim - 2))

    expert_x, gen_x = padded(expert_x), padded(gen_x)
    expert_w, gen_w = padded(expert_mask).astype(jnp.float32), padded(gen_mask).astype(jnp.float32)
    n_e, n_g = jnp.maximum(expert_w.sum(1), 1.0), jnp.maximum(gen_w.sum(1), 1.0)
    chunks = _chunk_plan(expert_w, gen_w, long)
    chunk_grad = jax.vmap(jax.value_and_grad(_chunk_loss), in_axes=(0, 0, 0, 0, 0, 0, None, 0, 0))

    def step(carry, key_step):
        params, opt_state = carry
        seeds = jax.vmap(lambda k: jax.random.bits(k, (2, 2), jnp.uint32))(key_step)

        def add_rows(start, size, acc):
            loss, grads = acc

            def rows_of(a):
                return jax.lax.dynamic_slice_in_dim(a, start, size, axis=1)

            chunk_loss, chunk_grads = chunk_grad(
                params,
                rows_of(expert_x),
                rows_of(expert_w),
                rows_of(gen_x),
                rows_of(gen_w),
                seeds,
                start,
                n_e,
                n_g,
            )
            return loss + chunk_loss, jax.tree.map(jnp.add, grads, chunk_grads)

        acc = (jnp.zeros(n_group), jax.tree.map(jnp.zeros_like, params))
        for size, count, start in zip(*chunks, strict=True):

            def add_chunk(i, a, size=size, start=start):
                return add_rows(start + i * size, size, a)

            acc = jax.lax.fori_loop(0, count, add_chunk, acc)
        loss, grads = acc
        updates, opt_state = jax.vmap(OPTIMIZER.update)(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), loss

    step_keys = jax.vmap(lambda k: jax.random.split(k, steps), out_axes=1)(key)  # [steps, G]
    (params, opt_state), losses = jax.lax.scan(step, (state.params, state.opt_state), step_keys)
    correct = None
    if with_accuracy:  # D on each member's rows in use only (0 past them, where the masks are 0)
        in_use = jax.vmap(rows_in_use)(expert_w, gen_w)
        p_e = jax.vmap(prob_expert_of_rows)(params, expert_x, in_use)
        p_g = jax.vmap(prob_expert_of_rows)(params, gen_x, in_use)
        correct = accuracy(p_e, p_g, expert_w, gen_w)
    metrics = DiscMetrics(loss_first=losses[0], loss_last=losses[-1], accuracy=correct)
    return DiscState(params, opt_state), metrics


def accuracy(p_expert_e, p_expert_g, expert_w, gen_w) -> jax.Array:
    """The share of rows D classifies right, over the last axis: ``D > 0.5`` on the expert's
    rows and ``< 0.5`` on the generator's, each side's share over its weights (masks), the two
    sides averaged."""
    n_e = jnp.maximum(expert_w.sum(-1), 1.0)
    n_g = jnp.maximum(gen_w.sum(-1), 1.0)
    right_e = jnp.sum((p_expert_e > 0.5) * expert_w, -1) / n_e
    return (right_e + jnp.sum((p_expert_g < 0.5) * gen_w, -1) / n_g) / 2


def flops_per_row_step(input_dim: int, hidden: int = 32) -> int:
    """Multiply-add FLOPs of one training row through one step: forward (2 per
    multiply-add) plus backward (4: the gradients of inputs and of weights)."""
    macs = input_dim * hidden + hidden * hidden + hidden
    return 6 * macs


def prob_expert(params, x: jax.Array) -> jax.Array:
    """``D(x)``: the probability that each row is expert data (dropout off)."""
    return jax.nn.sigmoid(NET.apply(params, x))


def prob_expert_of_rows(params, x: jax.Array, n_rows: jax.Array) -> jax.Array:
    """:func:`prob_expert` of the first ``n_rows`` rows of ``x`` (traced), 0 past them
    (:func:`gailjax.rows.over_rows`): a buffer's rows in use, not the whole buffer."""
    return over_rows(lambda rows: prob_expert(params, rows), x, n_rows)
