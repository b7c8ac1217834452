"""Counter-based draws (gailjax.hashing): a value per (key, index), whatever the array size."""

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import hashing


def test_uniform_at_depends_only_on_key_and_index():
    key = jax.random.key(3)
    big = np.asarray(hashing.uniform_at(key, jnp.arange(10_000)))
    small = np.asarray(hashing.uniform_at(key, jnp.arange(100)))
    np.testing.assert_array_equal(big[:100], small)  # the size of the draw changes nothing
    picked = np.asarray(hashing.uniform_at(key, jnp.array([7, 9_999])))
    np.testing.assert_array_equal(picked, big[[7, 9_999]])
    other = np.asarray(hashing.uniform_at(jax.random.key(4), jnp.arange(10_000)))
    assert abs(np.corrcoef(big, other)[0, 1]) < 0.05  # another key, other numbers


def test_uniform_at_is_uniform_on_the_unit_interval():
    u = np.asarray(hashing.uniform_at(jax.random.key(0), jnp.arange(200_000)))
    assert u.dtype == np.float32 and u.min() >= 0.0 and u.max() < 1.0
    counts = np.histogram(u, bins=10, range=(0, 1))[0] / u.size
    np.testing.assert_allclose(counts, 0.1, atol=0.003)
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.01  # neighbours independent


def test_fmix32_is_a_bijection_on_a_sample():
    x = jnp.arange(1 << 16, dtype=jnp.uint32) * jnp.uint32(65_537)
    assert np.unique(np.asarray(hashing.fmix32(x))).size == x.size
