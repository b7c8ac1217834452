"""Compile time of the discriminator's lockstep trainer alone: ``jax.jit(train_group)``
lowered and compiled for G members x R rows (no run), wall and process CPU seconds (CPU time
is less sensitive to other work on the machine).

    python benchmarks/disc_compile.py                 # G=16, R=2200 (MountainCar, access)
    python benchmarks/disc_compile.py --rows 5500     # CartPole with access to the expert
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--group", type=int, default=16)
    parser.add_argument("--rows", type=int, default=2200)
    parser.add_argument("--features", type=int, default=4)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args(argv)

    import jax
    import jax.numpy as jnp

    from gailjax import discriminator

    g, r, d = args.group, args.rows, args.features
    state = jax.vmap(lambda k: discriminator.init(k, d))(jax.random.split(jax.random.key(0), g))
    x, mask = jnp.ones((g, r, d)), jnp.ones((g, r), bool)
    keys = jax.random.split(jax.random.key(1), g)
    jitted = jax.jit(discriminator.train_group, static_argnums=(6, 7))
    wall, cpu = time.perf_counter(), time.process_time()
    lowered = jitted.lower(state, x, mask, x, mask, keys, args.steps, None)
    lower_wall = time.perf_counter() - wall
    lowered.compile()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    sizes = getattr(discriminator, "chunk_sizes", None)
    print(
        f"train_group G={g} R={r}: lower {lower_wall:.2f} s, lower+compile {wall:.2f} s wall, "
        f"{cpu:.2f} s CPU"
        + (f" (chunk sizes {sizes(discriminator.chunk_rows_for(r))})" if sizes else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
