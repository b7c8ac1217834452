"""The paper's whole grid, lockstep and in worker processes: wall time, runs/s, GFLOP/s.

Four measurements, in one run of this script, on this machine:

1. ceiling: a 32-wide matrix product ``[65536, 32] @ [32, 32]`` (the discriminator's hidden
   layer shape), timed in every worker process at once: the FLOP rate this machine gives such
   products with all workers busy;
2. the grid (``--preset paper``: 288 GAIL runs + 54 BC baselines, with their evaluations) run by
   ``gailjax.sweep.runner.run_grid`` into a fresh store, twice, each pass in a fresh process:
   **cold** with an empty compilation cache (a fresh temporary ``GAILJAX_CACHE_DIR``) and
   **warm** with the cache the cold pass filled (and a fresh store); for each, wall time
   (compilation included), runs per second, the discriminators' total training FLOPs (rows x
   steps x FLOPs per row, from every run's history) and the GFLOP/s that makes;
3. compile seconds per program set: in one fresh process on one CPU, without the cache,
   one run of each distinct compiled program set of the grid (``GroupTask.program``: one per
   environment for GAIL, one for BC), with JAX's own monitoring events: backend compilation
   (``/jax/core/compile/backend_compile_duration``) and tracing + lowering, per jitted
   function;
4. lockstep vs one-after-another on the same configurations: ``--compare`` tasks of the grid
   (by default the heaviest and the lightest GAIL groups) run once as a lockstep group and once
   as single runs (``lockstep=False``), in one worker on one CPU, compiled code excluded
   on both sides (each side is warmed up first).

    python benchmarks/sweep.py                       # the paper preset's GAIL + BC, all CPUs
    python benchmarks/sweep.py --algorithms all      # also DAgger, VIPER and AggreVaTe
    python benchmarks/sweep.py --preset smoke        # quick
    python benchmarks/sweep.py --compare 0           # skip the one-after-another comparison
    python benchmarks/sweep.py --quick               # MountainCar-v0, depth 1, run 0: minutes
    python benchmarks/sweep.py --envs CartPole-v1 --depths 1,2 --runs 1
    python benchmarks/sweep.py --passes cold         # one pass (cold or warm: warm needs cold)
    python benchmarks/sweep.py --engine both         # local and Ray side by side, scaling table

``--engine both`` runs the passes of step 2 on the local engine and then on Ray (a local Ray
instance of ``--workers`` CPUs, started and stopped by the sweep, its start counted), each
engine with its own fresh, empty compilation cache (so both cold passes start from the same
cache state), and prints them side by side with Ray's overhead, (ray - local) / local of the
cold wall time. Then a scaling table on paper from the measured per-task times (each task's
wall time in its worker, compilation included, from the rows of the cold pass): the critical
path (the longest task) and the predicted wall time on 1, 4, 16 and 64 nodes of 2 cores, by
placing the measured tasks longest first onto the least loaded core (what ``schedule`` does
with its estimates), for this grid and for the same grid with 5x the runs (the paper grid with
10 runs instead of 2).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import heapq
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import record  # benchmarks/record.py: results as data
import render_results

COMPILE_EVENTS = {
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
}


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
    from gailjax.sweep.tasks import GroupTask, run_task

    task = GroupTask.from_dict(task_dict)
    if lockstep:
        run_task(task)  # warm-up: compiles the group's programs
        started = time.perf_counter()
        run_task(task)
    else:
        singles = [dataclasses.replace(task, runs=(s,)) for s in task.runs]
        run_task(singles[0])  # warm-up
        started = time.perf_counter()
        for single in singles:
            run_task(single)
    return {"seconds": time.perf_counter() - started, "runs": len(task.runs)}


def profile_compilation(task_dicts: list[dict]) -> list[dict]:
    """Per task (one run of each program set): seconds of tracing, lowering and backend
    compilation by jitted function, from JAX's monitoring events; run in a fresh process."""
    from jax import monitoring

    from gailjax.sweep.tasks import GroupTask, run_task

    seconds: dict[tuple[str, str], float] = defaultdict(float)

    def listen(event, duration, **kwargs):
        if event in COMPILE_EVENTS:
            seconds[(COMPILE_EVENTS[event], str(kwargs.get("fun_name")))] += duration

    monitoring.register_event_duration_secs_listener(listen)
    out = []
    for d in task_dicts:
        seconds.clear()
        task = GroupTask.from_dict(d)
        started, cpu = time.perf_counter(), time.process_time()
        run_task(task)
        wall, cpu = time.perf_counter() - started, time.process_time() - cpu
        by_function: dict[str, dict] = defaultdict(lambda: dict(compile=0.0, trace=0.0, lower=0.0))
        for (kind, name), sec in seconds.items():
            by_function[name.removeprefix("jit(").removesuffix(")")][kind] += sec
        totals = {k: sum(f[k] for f in by_function.values()) for k in ("compile", "trace", "lower")}
        out.append(
            {
                "program": [str(p) for p in task.program],
                "task": task.key,
                "run_wall_seconds": wall,
                "run_cpu_seconds": cpu,
                **{f"{k}_seconds": v for k, v in totals.items()},
                "functions": dict(sorted(by_function.items(), key=lambda kv: -sum(kv[1].values()))),
            }
        )
    return out


def grid_pass(grid_runs, settings, args, store_dir: Path, engine: str = "local") -> dict:
    """One pass of the grid into a fresh store on ``engine``, in this process (the driver of
    its workers)."""
    from gailjax import cache
    from gailjax.sweep import Store
    from gailjax.sweep.runner import run_grid

    folder = cache.enable()  # the folder the parent chose (GAILJAX_CACHE_DIR)
    store = Store(store_dir)
    if store.rows():
        raise SystemExit(f"error: {store.path} is not empty; the benchmark needs a fresh store")
    started = time.perf_counter()
    ran = run_grid(
        grid_runs,
        store,
        n_eval_episodes=settings["n_eval_episodes"],
        workers=args.workers,
        group_size=args.group_size,
        progress=False,
        engine=engine,
        **settings["gail"],
    )
    wall = time.perf_counter() - started
    rows = store.rows()
    flops = sum(r.get("disc_flops", 0.0) for r in rows)
    worker_seconds: dict[str, float] = {}
    for r in rows:  # a run's share of its task's time, summed per algorithm
        algorithm = r["config"]["algorithm"]
        worker_seconds[algorithm] = worker_seconds.get(algorithm, 0.0) + r["seconds"]
    entries = sum(1 for p in folder.iterdir() if p.is_file()) if folder else 0
    return {
        "runs": ran,
        "gail_runs": sum(r["config"]["algorithm"] == "gail" for r in rows),
        "wall_seconds": wall,
        "runs_per_second": ran / wall,
        "disc_tflop": flops / 1e12,
        "disc_gflops_per_second": flops / wall / 1e9,
        "worker_seconds_by_algorithm": worker_seconds,
        "cache_entries_after": entries,
        "engine": engine,
        "task_seconds": task_seconds(rows),
        "gail_stopped_early": sum(bool(r["algorithm_config"].get("stopped_early")) for r in rows),
    }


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


def _engines_table(passes: dict, engines: list[str]) -> list[dict]:
    """Per engine, from its first (cold, if run) pass: wall time, task times, critical path,
    the scaling table on paper."""
    table = []
    for engine in engines:
        grid = next(g for g in passes.values() if g["engine"] == engine)
        tasks = grid["task_seconds"]
        table.append(
            {
                "engine": engine,
                "runs": grid["runs"],
                "wall_seconds": grid["wall_seconds"],
                "runs_per_second": grid["runs_per_second"],
                "tasks": len(tasks),
                "worker_seconds": sum(tasks.values()),
                "critical_path": max(tasks, key=tasks.get, default="-"),
                "critical_path_seconds": max(tasks.values(), default=0.0),
                "scaling": scaling_table(tasks.values()),
            }
        )
    if len(table) == 2:
        local, on_ray = table
        on_ray["overhead"] = (on_ray["wall_seconds"] - local["wall_seconds"]) / local[
            "wall_seconds"
        ]
    return table


def engine_tables(table: list[dict]) -> list[dict]:
    """Local against Ray (when both ran), and the scaling on paper from each engine's tasks."""
    out = []
    if len(table) == 2:
        out.append(
            record.table(
                "The grid on the local engine and on Ray, side by side (each from its own cold "
                "cache)",
                ["engine", "runs", "wall time", "runs/s", "tasks", "worker time, summed"],
                [
                    [
                        e["engine"],
                        e["runs"],
                        f"{e['wall_seconds']:.1f} s",
                        f"{e['runs_per_second']:.2f}",
                        e["tasks"],
                        f"{e['worker_seconds']:.1f} s",
                    ]
                    for e in table
                ],
                note=f"Ray's overhead: (ray - local) / local = {table[1]['overhead']:+.1%} of the "
                "wall time.",
            )
        )
    for e in table:
        out.append(
            record.table(
                f"Scaling on paper, from the {e['engine']} engine's {e['tasks']} task times "
                f"(critical path: {e['critical_path']}, {e['critical_path_seconds']:.1f} s)",
                ["nodes (2 cores each)", "this grid", "the grid with 5x the runs"],
                [
                    [
                        row["nodes"],
                        f"{row['grid_seconds']:.1f} s",
                        f"{row['grid_x5_seconds']:.1f} s",
                    ]
                    for row in e["scaling"]
                ],
            )
        )
    return out


def measure_table(passes, ceiling, workers, profiles, comparisons) -> dict:
    """Every pass's wall time, rate and discriminator arithmetic; the ceiling, compile times and
    the lockstep speed-ups."""
    rows = []
    for name, grid in passes.items():
        ran, n_gail = grid["runs"], grid["gail_runs"]
        rows += [
            [f"{name}: runs", f"{ran} ({n_gail} GAIL + {ran - n_gail} others)"],
            [f"{name}: wall time (compilation included)", f"{grid['wall_seconds']:.1f} s"],
            [f"{name}: runs per second", f"{grid['runs_per_second']:.2f}"],
            [
                f"{name}: discriminator",
                f"{grid['disc_tflop']:.2f} TFLOP at {grid['disc_gflops_per_second']:.1f} GFLOP/s "
                f"({grid['fraction_of_ceiling']:.0%})",
            ],
            [
                f"{name}: that arithmetic at the ceiling (a floor)",
                f"{grid['disc_seconds_at_ceiling']:.1f} s",
            ],
            [f"{name}: GAIL runs stopped early", grid["gail_stopped_early"]],
        ]
        for algorithm, seconds in sorted(grid["worker_seconds_by_algorithm"].items()):
            rows.append([f"{name}: worker time, {algorithm}", f"{seconds:.1f} s"])
    rows.append([f"32-wide matmul ceiling ({workers} workers)", f"{ceiling:.1f} GFLOP/s"])
    for p in profiles:
        rows.append(
            [
                f"compile, program {'/'.join(p['program'])}",
                f"{p['compile_seconds']:.1f} s (+ {p['trace_seconds'] + p['lower_seconds']:.1f} s "
                "trace/lower)",
            ]
        )
    for c in comparisons:
        rows.append([f"lockstep speed-up, {c['task']}", f"{c['speedup']:.2f}x"])
    return record.table("The grid, measured", ["measure", "value"], rows)


def select_runs(args):
    """The grid's grid_runs and settings, narrowed by --envs / --depths / --runs / --algorithms."""
    from gailjax.sweep.config import preset
    from gailjax.sweep.grid import paper_grid

    grid_runs, settings = preset(args.preset)
    if args.preset == "paper" and (args.envs or args.depths or args.runs):
        from gailjax.envs import ENV_NAMES

        grid_runs = paper_grid(
            envs=tuple(args.envs.split(",")) if args.envs else ENV_NAMES,
            depths=tuple(int(d) for d in args.depths.split(",")) if args.depths else (1, 2, 3),
            runs=tuple(range(args.runs)) if args.runs else (0, 1),
        )
    if args.algorithms != "all":
        wanted = set(args.algorithms.split(","))
        grid_runs = [s for s in grid_runs if s.algorithm in wanted]
    if args.disc_steps:  # the same grid, its discriminators trained for fewer steps
        settings = {**settings, "gail": {**settings["gail"], "disc_steps": args.disc_steps}}
    return grid_runs, settings


def _child(mode: str, payload: dict, env: dict) -> dict:
    """Run this script in ``mode`` in a fresh process; its last stdout line is JSON."""
    run = subprocess.run(
        [sys.executable, __file__, f"--child-{mode}", json.dumps(payload)],
        env=env,
        capture_output=True,
        text=True,
    )
    if run.returncode != 0:
        sys.stderr.write(run.stderr[-4000:])
        raise SystemExit(f"{mode} pass failed (exit status {run.returncode})")
    return json.loads(run.stdout.strip().splitlines()[-1])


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
        "--store", type=Path, default=None, help="folder for the passes' stores (default: temp)"
    )
    parser.add_argument(
        "--engine",
        default="local",
        choices=["local", "ray", "both"],
        help="where the grid runs (both: local, then Ray, side by side; each its own cold cache)",
    )
    parser.add_argument("--envs", default="", help="paper preset: comma-separated envs only")
    parser.add_argument("--depths", default="", help="paper preset: comma-separated depths only")
    parser.add_argument("--runs", type=int, default=0, help="paper preset: runs 0..N-1 only")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="the paper settings on MountainCar-v0, depth 1, run 0 (16 GAIL + 3 BC runs)",
    )
    parser.add_argument(
        "--disc-steps",
        type=int,
        default=0,
        help="override the preset's discriminator steps per epoch (e.g. 1: what the grid costs "
        "without its discriminators' arithmetic, the rest of the floor); 0: the preset's",
    )
    parser.add_argument(
        "--passes",
        default="cold,warm",
        help="grid passes: cold (empty compilation cache), warm (the cache cold filled)",
    )
    parser.add_argument(
        "--profile", type=int, default=1, help="1: compile seconds per program set; 0: skip"
    )
    parser.add_argument("--child-pass", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--child-profile", default=None, help=argparse.SUPPRESS)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "sweep.json"
    )
    args = parser.parse_args(argv)

    if args.quick:
        args.envs, args.depths, args.runs = args.envs or "MountainCar-v0", args.depths or "1", 1
    if args.child_pass is not None:
        payload = json.loads(args.child_pass)
        grid_runs, settings = select_runs(args)
        grid = grid_pass(grid_runs, settings, args, Path(payload["store"]), payload["engine"])
        print(json.dumps(grid))
        return 0
    if args.child_profile is not None:
        print(json.dumps(profile_compilation(json.loads(args.child_profile))))
        return 0

    from gailjax.sweep.local import WORKER_XLA_FLAGS, _on_one_cpu, _worker_init
    from gailjax.sweep.tasks import plan

    grid_runs, settings = select_runs(args)
    context = multiprocessing.get_context("spawn")
    print(f"grid: {len(grid_runs)} runs ({sum(s.algorithm == 'gail' for s in grid_runs)} GAIL)")

    # 1. the 32-wide matmul ceiling, every worker at once, each on its own CPU as the grid's
    pools, measuring = [], []
    for worker in range(args.workers):
        pools.append(
            concurrent.futures.ProcessPoolExecutor(
                1, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
            )
        )
        with _on_one_cpu(worker):  # a pool starts its process at its first submit
            measuring.append(pools[-1].submit(matmul_gflops, 2.0))
    per_worker = [f.result() for f in measuring]
    for pool in pools:
        pool.shutdown()
    ceiling = sum(per_worker)
    print(f"32-wide matmul ceiling: {ceiling:.1f} GFLOP/s ({args.workers} workers)", flush=True)

    tasks_all = plan(
        grid_runs,
        n_eval_episodes=settings["n_eval_episodes"],
        group_size=args.group_size,
        **settings["gail"],
    )

    # 2. the grid, cold then warm, each pass in a fresh process with a fresh store, on each
    # engine asked for (each engine its own cache: every engine's cold pass starts empty)
    engines = ["local", "ray"] if args.engine == "both" else [args.engine]
    passes = {}
    forwarded = [a for a in (argv if argv is not None else sys.argv[1:])]
    with tempfile.TemporaryDirectory() as tmp:
        for engine in engines:
            env = {k: v for k, v in os.environ.items() if k != "GAILJAX_NO_CACHE"}
            env["GAILJAX_CACHE_DIR"] = str(Path(tmp) / f"cache-{engine}")
            for name in [p for p in ("cold", "warm") if p in args.passes.split(",")]:
                label = name if len(engines) == 1 else f"{engine} {name}"
                folder = args.store or Path(tmp)
                store = str(folder / f"store-{engine}-{name}")
                payload = {"store": store, "engine": engine}
                run = subprocess.run(
                    [sys.executable, __file__, *forwarded, "--child-pass", json.dumps(payload)],
                    env=env,
                    capture_output=True,
                    text=True,
                )
                if run.returncode != 0:
                    sys.stderr.write(run.stderr[-4000:])
                    print(f"error: the {label} pass failed (exit status {run.returncode})")
                    return 1
                grid = json.loads(run.stdout.strip().splitlines()[-1])
                grid["fraction_of_ceiling"] = grid["disc_gflops_per_second"] / ceiling
                # no pass can be faster than its discriminators' arithmetic at the ceiling
                grid["disc_seconds_at_ceiling"] = grid["disc_tflop"] * 1e3 / ceiling
                passes[label] = grid
                print(
                    f"{label}: {grid['runs']} runs ({grid['gail_runs']} GAIL) in "
                    f"{grid['wall_seconds']:.1f} s = {grid['runs_per_second']:.2f} runs/s; "
                    f"discriminator training {grid['disc_tflop']:.2f} TFLOP at "
                    f"{grid['disc_gflops_per_second']:.1f} GFLOP/s "
                    f"({grid['fraction_of_ceiling']:.0%} of the ceiling); cache entries "
                    f"{grid['cache_entries_after']}",
                    flush=True,
                )
    engines_table = _engines_table(passes, engines)

    # 3. compile seconds per program set: one single-run task of each, fresh process, no cache
    profiles = []
    if args.profile:
        one_each = {}
        for t in tasks_all:
            one_each.setdefault(t.program, dataclasses.replace(t, runs=t.runs[:1]))
        env = {**os.environ, "GAILJAX_NO_CACHE": "1", "XLA_FLAGS": WORKER_XLA_FLAGS}
        env.pop("GAILJAX_CACHE_DIR", None)
        with _on_one_cpu(0):  # the child starts on one CPU, as a sweep worker
            profiles = _child("profile", [t.to_dict() for t in one_each.values()], env)
        for p in profiles:
            top = ", ".join(
                f"{name} {sum(v.values()):.1f}" for name, v in list(p["functions"].items())[:4]
            )
            print(
                f"program {'/'.join(p['program'])}: compile {p['compile_seconds']:.1f} s + "
                f"trace/lower {p['trace_seconds'] + p['lower_seconds']:.1f} s (one run: "
                f"{p['run_wall_seconds']:.1f} s wall); top: {top}",
                flush=True,
            )

    # 4. lockstep vs one after another, on the same configurations
    comparisons = []
    tasks = [t for t in tasks_all if t.algorithm == "gail"]
    chosen = [tasks[0], tasks[-1]][: args.compare] if tasks else []
    chosen = list({t.key: t for t in chosen}.values())
    with (
        concurrent.futures.ProcessPoolExecutor(
            1, mp_context=context, initializer=_worker_init, initargs=(os.getpid(),)
        ) as pool,
        _on_one_cpu(0),
    ):  # its process starts at the first submit, on one CPU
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

    tables = [*engine_tables(engines_table)]
    tables.append(measure_table(passes, ceiling, args.workers, profiles, comparisons))
    for t in tables:
        print()
        print(render_results.markdown_table(t))

    payload = {
        "args": {k: str(v) for k, v in vars(args).items()},
        "ceiling_gflops_per_worker": per_worker,
        "ceiling_gflops": ceiling,
        "passes": passes,
        "engines": engines_table,
        "compile_per_program": profiles,
        "lockstep_vs_sequential": comparisons,
    }
    record.save(args.out, "sweep", payload, tables, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
