"""The paper's whole grid, lockstep and in worker processes: wall time, runs/s, GFLOP/s.

Three measurements, in one run of this script, on this machine:

1. ceiling: a 32-wide matrix product ``[65536, 32] @ [32, 32]`` (the discriminator's hidden
   layer shape), timed in every worker process at once: the FLOP rate this machine gives such
   products with all workers busy;
2. the grid (``--preset paper``: 288 GAIL runs + 54 BC baselines, with their evaluations) run by
   ``gailjax.sweep.runner.run_grid`` into a fresh store: wall time (compilation included),
   runs per second, the discriminators' total training FLOPs (rows x steps x FLOPs per row,
   from every run's history) and the GFLOP/s that makes;
3. lockstep vs one-after-another on the same configurations: ``--compare`` tasks of the grid
   (by default the heaviest and the lightest GAIL groups) run once as a lockstep group and once
   as single runs (``lockstep=False``), in one single-threaded worker, compiled code excluded
   on both sides (each side is warmed up first).

``--engine both`` runs step 2 on the local engine and then on Ray (a local Ray instance of
``--workers`` CPUs, started and stopped by the sweep, its start counted), each into a fresh
store with a fresh, empty compilation cache (both cold: the same cache state), and prints them
side by side with Ray's overhead, (ray - local) / local of the wall time. Then a scaling table
on paper from the measured per-task times (each task's wall time in its worker, compilation
included, from the rows): the critical path (the longest task) and the predicted wall time on
1, 4, 16 and 64 nodes of 2 cores, by placing the measured tasks longest first onto the least
loaded core (what ``schedule`` does with its estimates), for this grid and for the same grid
with 5x the runs (the paper grid with 10 runs instead of 2).

    python benchmarks/sweep.py                       # the paper preset's GAIL + BC, all CPUs
    python benchmarks/sweep.py --algorithms all      # also DAgger, VIPER and AggreVaTe
    python benchmarks/sweep.py --preset smoke        # quick
    python benchmarks/sweep.py --compare 0           # skip the one-after-another comparison
    python benchmarks/sweep.py --engine both         # local and Ray side by side, scaling table
    python benchmarks/sweep.py --envs MountainCar-v0 # a subset of the preset: one environment
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import heapq
import json
import multiprocessing
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path


def matmul_gflops(seconds: float = 2.0) -> float:
    """GFLOP/s of ``[65536, 32] @ [32, 32]`` float32 products in this process."""
    import jax
    import jax.numpy as jnp

    x = jax.random.normal(jax.random.key(0), (65536, 32))
    w = jax.random.normal(jax.random.key(1), (32, 32))

    @jax.jit
    def many(x, w):
        def body(carry, _):
            # each product depends on the previous one, so none can be hoisted or skipped
            total = jnp.sum(x @ (w + carry))
            return jnp.tanh(total) * 1e-30, total

        return jax.lax.scan(body, jnp.float32(0), None, length=50)[1]

    many(x, w).block_until_ready()
    calls, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        many(x, w).block_until_ready()
        calls += 1
    elapsed = time.perf_counter() - started
    return calls * 50 * 2 * 65536 * 32 * 32 / elapsed / 1e9


def timed_task(task_dict: dict, lockstep: bool) -> dict:
    """Run one task's configurations lockstep or one after another; seconds without compiling."""
    from gailjax.sweep.runner import GroupTask, run_task

    task = GroupTask.from_dict(task_dict)
    if lockstep:
        run_task(task)  # warm-up: compiles the group's programs
        started = time.perf_counter()
        run_task(task)
    else:
        singles = [dataclasses.replace(task, specs=(s,)) for s in task.specs]
        run_task(singles[0])  # warm-up
        started = time.perf_counter()
        for single in singles:
            run_task(single)
    return {"seconds": time.perf_counter() - started, "runs": len(task.specs)}


def sweep_once(engine: str, specs, settings: dict, args, folder: Path) -> dict:
    """The grid into a fresh store under ``folder`` on ``engine``, with a fresh empty
    compilation cache (its workers find the folder in the environment): wall time, rows."""
    from gailjax import cache
    from gailjax.sweep import Store
    from gailjax.sweep.runner import run_grid

    store = Store(folder / f"store-{engine}")
    if store.rows():
        raise SystemExit(f"error: {store.path} is not empty; the benchmark needs a fresh store")
    if not os.environ.get(cache.ENV_OFF):
        os.environ[cache.ENV_DIR] = str(folder / f"cache-{engine}")  # cold, for each engine
    started = time.perf_counter()
    ran = run_grid(
        specs,
        store,
        n_eval_episodes=settings["n_eval_episodes"],
        workers=args.workers,
        group_size=args.group_size,
        engine=engine,
        **settings["gail"],
    )
    wall = time.perf_counter() - started
    return {"engine": engine, "ran": ran, "wall": wall, "rows": store.rows()}


def task_seconds(rows) -> dict[str, float]:
    """Each task's wall time in its worker (compilation included): its rows' shares summed."""
    tasks: dict[str, float] = defaultdict(float)
    for r in rows:
        tasks[r["group"]["key"]] += r["seconds"]
    return dict(tasks)


def makespan(durations, cores: int) -> float:
    """Wall time of ``durations`` placed longest first onto the least loaded of ``cores``."""
    loads = [0.0] * cores
    heapq.heapify(loads)
    for d in sorted(durations, reverse=True):
        heapq.heappush(loads, heapq.heappop(loads) + d)
    return max(loads)


def scaling_table(durations, nodes=(1, 4, 16, 64), cores_per_node: int = 2) -> list[dict]:
    return [
        {
            "nodes": n,
            "cores": n * cores_per_node,
            "grid_seconds": makespan(durations, n * cores_per_node),
            "grid_x5_seconds": makespan(list(durations) * 5, n * cores_per_node),
        }
        for n in nodes
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", default="paper", choices=["paper", "smoke"])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--group-size", type=int, default=16)
    parser.add_argument(
        "--compare",
        type=int,
        default=2,
        help="GAIL tasks to time lockstep vs one after another (heaviest and lightest first)",
    )
    parser.add_argument(
        "--algorithms",
        default="gail,bc",
        help="which of the preset's algorithms to run (comma-separated; 'all' for every one: "
        "the paper preset also has DAgger, VIPER and AggreVaTe). The speed target is for the "
        "288 GAIL runs + the BC baselines",
    )
    parser.add_argument(
        "--engine",
        default="local",
        choices=["local", "ray", "both"],
        help="where the grid runs (both: local, then Ray, side by side)",
    )
    parser.add_argument(
        "--envs", default=None, help="only these environments of the preset (comma-separated)"
    )
    parser.add_argument(
        "--store", type=Path, default=None, help="folder for the stores and caches (default: temp)"
    )
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "sweep.json"
    )
    args = parser.parse_args(argv)

    from gailjax.provenance import machine_info
    from gailjax.sweep.config import preset
    from gailjax.sweep.runner import _worker_init, plan

    specs, settings = preset(args.preset)
    if args.algorithms != "all":
        wanted = set(args.algorithms.split(","))
        specs = [s for s in specs if s.algorithm in wanted]
    if args.envs:
        wanted = set(args.envs.split(","))
        specs = [s for s in specs if s.env in wanted]
    context = multiprocessing.get_context("spawn")

    # 1. the 32-wide matmul ceiling, every worker at once
    with concurrent.futures.ProcessPoolExecutor(
        args.workers, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
    ) as pool:
        per_worker = list(pool.map(matmul_gflops, [2.0] * args.workers))
    ceiling = sum(per_worker)
    print(f"32-wide matmul ceiling: {ceiling:.1f} GFLOP/s ({args.workers} workers)", flush=True)

    # 2. the whole grid into a fresh store, on each engine asked for
    engines = ["local", "ray"] if args.engine == "both" else [args.engine]
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.store or Path(tmp)
        sweeps = [sweep_once(engine, specs, settings, args, folder) for engine in engines]
    for sweep in sweeps:
        print(f"{sweep['engine']}: {sweep['ran']} runs in {sweep['wall']:.1f} s", flush=True)
    wall, ran, rows = sweeps[0]["wall"], sweeps[0]["ran"], sweeps[0]["rows"]
    flops = sum(r.get("disc_flops", 0.0) for r in rows)
    worker_seconds: dict[str, float] = {}
    for r in rows:  # a run's share of its task's time, summed per algorithm
        algorithm = r["config"]["algorithm"]
        worker_seconds[algorithm] = worker_seconds.get(algorithm, 0.0) + r["seconds"]
    n_gail = sum(r["config"]["algorithm"] == "gail" for r in rows)
    grid = {
        "engine": sweeps[0]["engine"],
        "runs": ran,
        "gail_runs": n_gail,
        "wall_seconds": wall,
        "runs_per_second": ran / wall,
        "disc_tflop": flops / 1e12,
        "disc_gflops_per_second": flops / wall / 1e9,
        "fraction_of_ceiling": flops / wall / 1e9 / ceiling,
        "worker_seconds_by_algorithm": worker_seconds,
    }
    print(
        f"grid ({grid['engine']}): {ran} runs ({n_gail} GAIL) in {wall:.1f} s = "
        f"{ran / wall:.2f} runs/s; discriminator training {flops / 1e12:.2f} TFLOP at "
        f"{flops / wall / 1e9:.1f} GFLOP/s ({grid['fraction_of_ceiling']:.0%} of the ceiling)",
        flush=True,
    )
    engines_table = []
    for sweep in sweeps:
        tasks = task_seconds(sweep["rows"])
        engines_table.append(
            {
                "engine": sweep["engine"],
                "runs": sweep["ran"],
                "wall_seconds": sweep["wall"],
                "runs_per_second": sweep["ran"] / sweep["wall"],
                "tasks": len(tasks),
                "task_seconds": tasks,
                "worker_seconds": sum(tasks.values()),
                "critical_path_seconds": max(tasks.values(), default=0.0),
                "scaling": scaling_table(tasks.values()),
            }
        )
    if len(sweeps) == 2:
        local, on_ray = engines_table
        overhead = (on_ray["wall_seconds"] - local["wall_seconds"]) / local["wall_seconds"]
        print("\n| engine | runs | wall time | runs/s | tasks | worker time, summed |")
        print("|---|---|---|---|---|---|")
        for e in engines_table:
            print(
                f"| {e['engine']} | {e['runs']} | {e['wall_seconds']:.1f} s | "
                f"{e['runs_per_second']:.2f} | {e['tasks']} | {e['worker_seconds']:.1f} s |"
            )
        print(f"\nRay's overhead: (ray - local) / local = {overhead:+.1%} of the wall time")
    else:
        overhead = None
    for e in engines_table:
        longest = max(e["task_seconds"], key=e["task_seconds"].get, default="-")
        print(
            f"\nscaling on paper, from the {e['engine']} engine's {e['tasks']} task times "
            f"(critical path: {longest}, {e['critical_path_seconds']:.1f} s):\n"
        )
        print("| nodes (2 cores each) | this grid | the grid with 5x the runs |")
        print("|---|---|---|")
        for row in e["scaling"]:
            print(
                f"| {row['nodes']} | {row['grid_seconds']:.1f} s | {row['grid_x5_seconds']:.1f} s |"
            )

    # 3. lockstep vs one after another, on the same configurations
    comparisons = []
    tasks = [
        t
        for t in plan(
            specs,
            n_eval_episodes=settings["n_eval_episodes"],
            group_size=args.group_size,
            **settings["gail"],
        )
        if t.algorithm == "gail"
    ]
    chosen = [tasks[0], tasks[-1]][: args.compare] if tasks else []
    chosen = list({t.key: t for t in chosen}.values())
    with concurrent.futures.ProcessPoolExecutor(
        1, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
    ) as pool:
        for task in chosen:
            lock = pool.submit(timed_task, task.to_dict(), True).result()
            seq = pool.submit(timed_task, task.to_dict(), False).result()
            comparisons.append(
                {
                    "task": task.key,
                    "runs": lock["runs"],
                    "lockstep_seconds": lock["seconds"],
                    "sequential_seconds": seq["seconds"],
                    "speedup": seq["seconds"] / lock["seconds"],
                }
            )
            print(
                f"{task.key}: {lock['runs']} runs lockstep {lock['seconds']:.1f} s, one after "
                f"another {seq['seconds']:.1f} s: {seq['seconds'] / lock['seconds']:.2f}x "
                "(one worker, compiled)",
                flush=True,
            )

    print("\n| measure | value |\n|---|---|")
    print(f"| runs | {ran} ({n_gail} GAIL + {ran - n_gail} others) |")
    print(f"| wall time (compilation included) | {wall:.1f} s |")
    print(f"| runs per second | {ran / wall:.2f} |")
    print(f"| discriminator training | {flops / 1e12:.2f} TFLOP |")
    print(f"| achieved | {flops / wall / 1e9:.1f} GFLOP/s |")
    print(f"| 32-wide matmul ceiling ({args.workers} workers) | {ceiling:.1f} GFLOP/s |")
    for algorithm, seconds in sorted(worker_seconds.items()):
        print(f"| worker time, {algorithm} | {seconds:.1f} s |")
    for c in comparisons:
        print(f"| lockstep speed-up, {c['task']} | {c['speedup']:.2f}x |")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "args": {k: str(v) for k, v in vars(args).items()},
                "ceiling_gflops_per_worker": per_worker,
                "ceiling_gflops": ceiling,
                "grid": grid,
                "engines": engines_table,
                "ray_overhead": overhead,
                "lockstep_vs_sequential": comparisons,
                "machine": machine_info(),
            },
            indent=2,
        )
    )
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
