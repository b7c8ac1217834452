"""Where the discriminator's time goes, in one process on one CPU (as a sweep worker runs):
the lockstep trainer alone against the 32-wide matmul ceiling, with and without its dropout
hash, at several chunk sizes; and the hidden layer's product in the layouts issue 14
asked about (batched per member, a loop of 2-D products, block-diagonal packs of 2-16
members), each as useful GFLOP/s (the FLOPs of the 32-wide products, not of the packed ones).
``--ops`` also profiles one call of the default trainer and prints where its time goes, per
XLA operation (JAX's profiler with XLA's CPU trace events, from a Perfetto trace), each with
what it computes (the root of its fused computation, from the compiled program's HLO).

    python benchmarks/disc_layouts.py
    python benchmarks/disc_layouts.py --group 16 --rows 2200 --features 6 --steps 100
    python benchmarks/disc_layouts.py --ops
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import record as results_record  # benchmarks/record.py: results as data

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "disc_layouts.json"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--group", type=int, default=16, help="members trained in lockstep")
    p.add_argument("--rows", type=int, default=2200, help="valid rows per member and side")
    p.add_argument("--features", type=int, default=6, help="discriminator input width")
    p.add_argument("--steps", type=int, default=100, help="Adam steps per timed call")
    p.add_argument("--repeats", type=int, default=3, help="timed calls (the minimum is kept)")
    p.add_argument("--chunks", default="1024,2048,4096", help="long-chunk sizes to try")
    p.add_argument(
        "--ops", action="store_true", help="profile the default trainer per XLA operation"
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    # one CPU, as gailjax.sweep's workers (before jax starts its backend, which sizes its thread
    # pool by the CPUs the process may use; the flags alone do not confine it)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    os.environ.setdefault(
        "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    )
    if args.ops:  # XLA's CPU runtime emits an event per operation only with this flag
        os.environ["XLA_FLAGS"] += " --xla_cpu_enable_xprof_traceme=true"
    import jax
    import jax.numpy as jnp
    import numpy as np

    from gailjax import discriminator as disc

    def best(fn, *a, repeats=args.repeats):
        jax.block_until_ready(fn(*a))
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(fn(*a))
            times.append(time.perf_counter() - start)
        return min(times)

    mm = jax.jit(lambda a, b: a @ b)
    big, small = jnp.ones((65536, 32)), jnp.ones((32, 32))
    ceiling = 2 * 65536 * 32 * 32 / best(mm, big, small, repeats=30) / 1e9
    print(f"32-wide matmul ceiling, one CPU: {ceiling:.1f} GFLOP/s", flush=True)

    g, r, d, steps = args.group, args.rows, args.features, args.steps
    state = jax.vmap(lambda k: disc.init(k, d))(jax.random.split(jax.random.key(0), g))
    x = jax.random.normal(jax.random.key(2), (g, r, d))
    mask = jnp.ones((g, r), bool)
    keys = jax.random.split(jax.random.key(1), g)
    flops = g * 2 * r * steps * disc.flops_per_row_step(d)
    trainer_rows = []
    original_mask = disc.dropout_keep_mask
    variants = [(int(c), True) for c in args.chunks.split(",")] + [(None, False)]
    for chunk, dropout in variants:
        disc.dropout_keep_mask = (
            original_mask if dropout else (lambda seed, first, shape: jnp.ones(shape, bool))
        )
        fn = jax.jit(
            lambda s, xe, me, xg, mg, k, c=chunk: disc.train_group(s, xe, me, xg, mg, k, steps, c)
        )
        seconds = best(fn, state, x, mask, x, mask, keys)
        rate = flops / seconds / 1e9
        name = f"trainer, chunks of {chunk or disc.chunk_rows_for(r)}" + (
            "" if dropout else ", no dropout"
        )
        trainer_rows.append(
            {"variant": name, "seconds": seconds, "gflops": rate, "fraction": rate / ceiling}
        )
        line = f"{name:44s} {seconds:7.3f} s  {rate:6.1f} GFLOP/s  {rate / ceiling:4.0%}"
        print(line, flush=True)
    disc.dropout_keep_mask = original_mask
    op_rows = []
    if args.ops:
        fn = jax.jit(lambda s, xe, me, xg, mg, k: disc.train_group(s, xe, me, xg, mg, k, steps))
        op_rows = profile_ops(fn, (state, x, mask, x, mask, keys))

    rows, h = 4096, 32  # one long chunk: 2 x 2048 rows per member
    useful = 2 * g * rows * h * h
    hx = jax.random.normal(jax.random.key(3), (g, rows, h))
    hw = jax.random.normal(jax.random.key(4), (g, h, h))
    loop = jax.jit(lambda a, b: jnp.stack([a[i] @ b[i] for i in range(g)]))
    layout_rows = []

    def record(name, seconds):
        rate = useful / seconds / 1e9
        layout_rows.append({"layout": name, "seconds": seconds, "useful_gflops": rate})
        print(f"{name:44s} {seconds * 1e3:7.3f} ms {rate:6.1f} useful GFLOP/s", flush=True)

    batched = jax.jit(lambda a, b: jnp.einsum("gri,gij->grj", a, b))
    record(f"batched [{g},{rows},{h}] @ [{g},{h},{h}]", best(batched, hx, hw, repeats=30))
    record(f"a loop of {g} 2-D products", best(loop, hx, hw, repeats=30))
    for p in (2, 4, 8, 16):
        if g % p:
            continue
        packed_x = hx.reshape(g // p, p, rows, h).transpose(0, 2, 1, 3).reshape(g // p, rows, p * h)
        packed_w = np.zeros((g // p, p * h, p * h), np.float32)
        blocks = np.asarray(hw).reshape(g // p, p, h, h)
        for i in range(p):
            packed_w[:, i * h : (i + 1) * h, i * h : (i + 1) * h] = blocks[:, i]
        name = f"block-diagonal packs of {p}: [{g // p},{rows},{p * h}]"
        record(name, best(batched, packed_x, jnp.asarray(packed_w), repeats=30))

    payload = {
        "args": {k: str(v) for k, v in vars(args).items()},
        "ceiling_gflops": ceiling,
        "trainer": trainer_rows,
        "layouts": layout_rows,
        "ops": op_rows,
    }
    results_record.save(
        args.out, "disc_layouts", payload, tables(ceiling, trainer_rows, layout_rows, op_rows), argv
    )
    return 0


def tables(ceiling, trainer_rows, layout_rows, op_rows) -> list[dict]:
    """The trainer against the ceiling, the hidden layer's layouts, and (--ops) the profile."""
    out = [
        results_record.table(
            f"The lockstep discriminator trainer, one CPU, against the 32-wide matmul ceiling "
            f"({ceiling:.1f} GFLOP/s)",
            ["variant", "seconds", "GFLOP/s", "of the ceiling"],
            [
                [r["variant"], f"{r['seconds']:.3f}", f"{r['gflops']:.1f}", f"{r['fraction']:.0%}"]
                for r in trainer_rows
            ],
        ),
        results_record.table(
            "The hidden layer's product in each layout (useful GFLOP/s: the 32-wide products' "
            "FLOPs)",
            ["layout", "ms", "useful GFLOP/s"],
            [
                [r["layout"], f"{r['seconds'] * 1e3:.3f}", f"{r['useful_gflops']:.1f}"]
                for r in layout_rows
            ],
        ),
    ]
    if op_rows:
        out.append(
            results_record.table(
                "One call of the default trainer, per XLA operation (largest first)",
                ["operation", "ms", "share", "calls", "computes"],
                [
                    [
                        f"`{r['op']}`",
                        f"{r['ms']:.2f}",
                        f"{r['share']:.1%}",
                        r["calls"],
                        f"`{r['computes'][:90]}`",
                    ]
                    for r in op_rows
                ],
            )
        )
    return out


def _describe_ops(hlo: str) -> dict[str, str]:
    """Each instruction of a compiled HLO module's text -> its result shape and its operation
    (for a fusion, the root operation of its fused computation)."""
    import re

    roots, instructions = {}, {}
    computation = None
    for line in hlo.splitlines():
        head = re.match(r"^%?([\w.-]+) \(", line)
        if head and line.rstrip().endswith("{"):
            computation = head.group(1)
            continue
        m = re.match(r"^\s*(ROOT )?%([\w.-]+) = (\S+) ([\w-]+)\((.*)", line)
        if not m:
            continue
        root, name, shape, op, rest = m.groups()
        called = re.search(r"calls=%([\w.-]+)", rest)
        instructions[name] = (shape.split("{")[0], op, called.group(1) if called else None)
        if root and computation:
            roots[computation] = op
    return {
        name: f"{shape} {roots.get(called, what) if called else what}"
        for name, (shape, what, called) in instructions.items()
    }


def profile_ops(fn, args, top: int = 20) -> list[dict]:
    """One profiled call of ``fn``: its time per XLA operation, largest first."""
    import collections
    import gzip
    import tempfile

    import jax

    described = _describe_ops(fn.lower(*args).compile().as_text())
    jax.block_until_ready(fn(*args))
    with tempfile.TemporaryDirectory() as folder:
        jax.profiler.start_trace(folder, create_perfetto_trace=True)
        jax.block_until_ready(fn(*args))
        jax.profiler.stop_trace()
        (trace,) = Path(folder).rglob("*.trace.json.gz")
        events = json.loads(gzip.decompress(trace.read_bytes()))
    events = events["traceEvents"] if isinstance(events, dict) else events
    micros, calls = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X" and e.get("name") in described:
            micros[e["name"]] += e.get("dur", 0)
            calls[e["name"]] += 1
    total = sum(micros.values())
    print(f"the default trainer, one call, per XLA operation ({total / 1e3:.1f} ms in all):")
    rows = []
    for name, us in micros.most_common(top):
        rows.append(
            {
                "op": name,
                "ms": us / 1e3,
                "share": us / total,
                "calls": calls[name],
                "computes": described[name],
            }
        )
        print(
            f"  {us / 1e3:8.2f} ms {us / total:5.1%} x{calls[name]:<5d} {name:26s} "
            f"{described[name][:90]}",
            flush=True,
        )
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
