"""A row-wise function over the rows a fixed-size buffer uses, not over the whole buffer.

GAIL's buffers have a fixed capacity (nothing recompiles as the data grows) and use a prefix
of it: 837-1336 of 5500 rows in a paper-grid CartPole-v1 task's last epoch. A function of
each row (the expert's action costs, the discriminator's output) computed on the whole buffer
costs ~4x what the rows in use need. :func:`over_rows` computes it chunk by chunk, for as many
chunks as the rows in use fill (a traced trip count: no recompilation), and leaves 0 past them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

ROW_CHUNK = 256  # rows per call of the function


def over_rows(
    fn,
    rows: jax.Array,
    n_rows: jax.Array,
    out_shape: tuple[int, ...] = (),
    dtype=jnp.float32,
    chunk: int = ROW_CHUNK,
) -> jax.Array:
    """``fn`` of the first ``n_rows`` rows of ``rows`` ``[N, ...]``, in whole chunks of
    ``chunk`` rows; 0 for the rows past those chunks. ``fn`` maps ``[chunk, ...]`` rows to
    ``[chunk, *out_shape]`` values of ``dtype``, row by row (given, so that ``fn`` is traced
    once); ``n_rows`` may be traced (and batched under vmap). A chunk's rows are those of the
    same chunk of ``rows`` padded to whole chunks, whatever ``N``; jittable."""
    total = rows.shape[0]
    padded_total = -(-total // chunk) * chunk
    padded = jnp.pad(rows, [(0, padded_total - total)] + [(0, 0)] * (rows.ndim - 1))
    n_chunks = (jnp.clip(n_rows, 0, total) + chunk - 1) // chunk

    def one_chunk(i, out):
        start = i * chunk
        values = fn(jax.lax.dynamic_slice_in_dim(padded, start, chunk)).astype(dtype)
        return jax.lax.dynamic_update_slice_in_dim(out, values, start, 0)

    out0 = jnp.zeros((padded_total, *out_shape), dtype)
    return jax.lax.fori_loop(0, n_chunks, one_chunk, out0)[:total]


def rows_in_use(*masks: jax.Array) -> jax.Array:
    """One past the last row any of ``masks`` (``[N]`` bool, or weights) marks: the
    ``n_rows`` of :func:`over_rows` for rows that are not a prefix."""
    used = jnp.zeros(masks[0].shape, bool)
    for mask in masks:
        used = used | (mask > 0)
    return 1 + jnp.max(jnp.where(used, jnp.arange(used.shape[0]), -1))
