"""The discriminator (gailjax.discriminator): optax BCE, chunked full-batch gradients, the
counter-based dropout, and G members trained side by side."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from gailjax import discriminator


def _stack(items):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *items)


@jax.jit
def _reference_step(state, ex, ex_mask, gx, gx_mask, step_key):
    """One Adam step on the unchunked full-batch BCE gradient: the reference the chunked
    trainers must match (jitted: op by op it took longer than the training under test)."""
    grads = jax.grad(discriminator.bce_loss)(state.params, ex, ex_mask, gx, gx_mask, step_key)
    updates, _ = discriminator.OPTIMIZER.update(grads, state.opt_state, state.params)
    return optax.apply_updates(state.params, updates)


def test_discriminator_separates_a_separable_case():
    rng = np.random.default_rng(0)
    expert_x = jnp.asarray(rng.normal(2.0, 0.5, size=(300, 3)), jnp.float32)
    gen_x = jnp.asarray(rng.normal(-2.0, 0.5, size=(300, 3)), jnp.float32)
    mask = jnp.ones(300, bool)
    state = discriminator.init(jax.random.key(0), 3)
    state, m = jax.jit(discriminator.train, static_argnames="steps")(
        state, expert_x, mask, gen_x, mask, jax.random.key(1), steps=200
    )
    assert float(m.accuracy) > 0.99 and float(m.loss_last) < 0.1 < float(m.loss_first)
    assert float(discriminator.prob_expert(state.params, expert_x).min()) > 0.9
    assert float(discriminator.prob_expert(state.params, gen_x).max()) < 0.1


def test_discriminator_loss_is_optax_bce_and_chunks_give_the_full_batch_gradient():
    rng = np.random.default_rng(1)
    rows = 700  # three chunks of 256, the last partly padding
    ex = jnp.asarray(rng.normal(size=(rows, 5)), jnp.float32)
    gx = jnp.asarray(rng.normal(size=(rows, 5)), jnp.float32)
    mask = jnp.arange(rows) < 600
    state = discriminator.init(jax.random.key(0), 5)
    # no dropout: the loss is optax's sigmoid BCE, expert = 1, generator = 0, masked means
    le = discriminator.NET.apply(state.params, ex)
    lg = discriminator.NET.apply(state.params, gx)
    expected = (
        optax.sigmoid_binary_cross_entropy(le[:600], 1.0).mean()
        + optax.sigmoid_binary_cross_entropy(lg[:600], 0.0).mean()
    )
    via_probs = (
        -jnp.log(discriminator.prob_expert(state.params, ex[:600])).mean()
        - jnp.log(1 - discriminator.prob_expert(state.params, gx[:600])).mean()
    )
    np.testing.assert_allclose(expected, via_probs, rtol=1e-5)
    # one chunked training step == one Adam step on the full-batch gradient (same dropout masks)
    key = jax.random.key(3)
    new_state, _ = discriminator.train(state, ex, mask, gx, mask, key, steps=1)
    manual = _reference_step(state, ex, mask, gx, mask, jax.random.split(key, 1)[0])
    for a, b in zip(jax.tree.leaves(new_state.params), jax.tree.leaves(manual), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_dropout_mask_keeps_80_percent_independently():
    keep = np.asarray(
        discriminator.dropout_keep_mask(jnp.array([7, 11], jnp.uint32), jnp.int32(0), (20000, 32))
    )
    assert abs(keep.mean() - 0.8) < 0.005
    assert np.all(np.abs(keep.mean(axis=0) - 0.8) < 0.02)
    other = np.asarray(
        discriminator.dropout_keep_mask(jnp.array([7, 12], jnp.uint32), jnp.int32(0), (20000, 32))
    )
    assert abs(np.corrcoef(keep.ravel(), other.ravel())[0, 1]) < 0.01
    shifted = np.asarray(
        discriminator.dropout_keep_mask(jnp.array([7, 11], jnp.uint32), jnp.int32(100), (50, 32))
    )
    np.testing.assert_array_equal(shifted, keep[100:150])  # a row's mask depends on its index only


# chunk plans (long / 256 / 64 rows): 700 rows, 0 / 2 / 2; 3000 rows at 2048, 1 / 1 / 1 past
# skipped leading rows; -m slow adds 3000 rows at 1024, 1 / 0 / 4 from an unaligned start
@pytest.mark.parametrize(
    "rows, valid, chunk_rows",
    [
        (700, (0, 600), None),
        (3000, (300, 2600), 2048),
        pytest.param(3000, (700, 1900), 1024, marks=pytest.mark.slow),
    ],
)
def test_group_training_gives_each_member_its_full_batch_gradient(rows, valid, chunk_rows):
    # members with different valid ranges (long and short chunks, leading rows skipped): one
    # lockstep step is, for each member, one Adam step on its own full-batch gradient
    rng = np.random.default_rng(2)
    n_group = 3
    ex = jnp.asarray(rng.normal(size=(n_group, rows, 5)), jnp.float32)
    gx = jnp.asarray(rng.normal(size=(n_group, rows, 5)) + 0.3, jnp.float32)
    idx = np.arange(rows)
    ends = [valid[1], valid[1] // 2, 0]  # the last member has no data at all
    masks = jnp.asarray(np.stack([(idx >= valid[0]) & (idx < e) for e in ends]))
    states = [discriminator.init(jax.random.key(i), 5) for i in range(n_group)]
    keys = jax.random.split(jax.random.key(4), n_group)
    group, _ = discriminator.train_group(_stack(states), ex, masks, gx, masks, keys, 1, chunk_rows)
    for m in range(n_group):
        step_key = jax.random.split(keys[m], 1)[0]
        manual = _reference_step(states[m], ex[m], masks[m], gx[m], masks[m], step_key)
        got = jax.tree.map(lambda a, m=m: a[m], group.params)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(manual), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_d_of_the_rows_in_use_only():
    """D on a buffer's rows in use equals prob_expert there, is 0 past them, and the rows in
    use of masks with gaps end at the last marked row."""
    from gailjax import rows

    params = discriminator.init(jax.random.key(0), 6).params
    x = jax.random.normal(jax.random.key(1), (2 * rows.ROW_CHUNK + 9, 6))
    mask = jnp.zeros(x.shape[0], bool).at[jnp.array([3, rows.ROW_CHUNK + 4])].set(True)
    n = rows.rows_in_use(mask, jnp.zeros_like(mask))
    assert int(n) == rows.ROW_CHUNK + 5
    assert int(rows.rows_in_use(jnp.zeros_like(mask))) == 0
    got = np.asarray(jax.jit(discriminator.prob_expert_of_rows)(params, x, n))
    full = np.asarray(jax.jit(discriminator.prob_expert)(params, x))
    np.testing.assert_allclose(got[: 2 * rows.ROW_CHUNK], full[: 2 * rows.ROW_CHUNK], rtol=1e-6)
    assert not got[2 * rows.ROW_CHUNK :].any() and full[2 * rows.ROW_CHUNK :].all()
