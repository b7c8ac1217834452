"""Counter-based random numbers: a value per index, whatever the array's size.

``jax.random.uniform(key, (n,))`` gives different numbers at index ``i`` for different ``n``.
Where a run must not depend on the size of the buffer it lives in (a GAIL run alone, or in a
lockstep group whose buffers are larger), draws come from a hash of (key, index) instead:
murmur3's 32-bit finaliser, mixed with 64 bits taken from the key. Good enough for
independent-looking coin flips and sampling; not cryptographic.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def fmix32(x: jax.Array) -> jax.Array:
    """murmur3's 32-bit finaliser: a bijection on uint32 that mixes every input bit."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x85EBCA6B)
    x = x ^ (x >> 13)
    x = x * jnp.uint32(0xC2B2AE35)
    return x ^ (x >> 16)


def hash_bits(seed: jax.Array, counter: jax.Array) -> jax.Array:
    """32 random-looking bits for each ``counter`` (uint32), under ``seed`` (``uint32[2]``)."""
    counter = counter.astype(jnp.uint32)
    return fmix32((counter ^ seed[1]) * jnp.uint32(0x9E3779B1) + seed[0])


def uniform_at(key: jax.Array, index: jax.Array) -> jax.Array:
    """A uniform float32 in ``[0, 1)`` for each integer ``index``: the same value for the same
    (key, index) whatever else is drawn; jittable."""
    seed = jax.random.bits(key, (2,), jnp.uint32)
    bits = hash_bits(seed, index)
    return (bits >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)
