"""Where a command line's wall time goes, and the floor under it (issue 14).

For each command (``--commands``: ``default`` is the README's ``gailjax extract``, ``gail`` is
``gailjax extract --algo gail --all-options`` on ``--env``), with a fresh compilation cache
(a temporary ``GAILJAX_CACHE_DIR``):

* **cold** and **warm** wall time of ``python -m gailjax ...`` in fresh processes (the first
  with the cache empty, then ``--repeats`` with the cache it filled; the median is printed);
* in one more fresh process with the warm cache, the parts: Python's own start, importing the
  dependencies gailjax is built on (jax, scikit-learn, gymnax as ``gailjax._gymnax`` imports it,
  flax, optax), importing gailjax's command line, the command's first call (with JAX's
  monitoring events: tracing, lowering, backend compilation and loads from the cache), the same
  command called again in that process (nothing left to trace or compile: the run's own work,
  host and device), and the time from the end of the command to the end of the process, with the
  usual interpreter exit and with the command's own (``gailjax.cli.console``, which skips the
  teardown).

The floor printed is Python's start + the dependencies' imports + the second call: what any
run of the same work pays on this machine even if nothing were traced, lowered, compiled or
torn down.

    python benchmarks/cold_start.py
    python benchmarks/cold_start.py --commands gail --env CartPole-v1 --repeats 5
    git worktree add /tmp/before HEAD~1 && python benchmarks/cold_start.py --baseline /tmp/before
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import record  # benchmarks/record.py: results as data

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "cold_start.json"
DEPENDENCIES = ("jax", "sklearn.tree", "gymnax", "flax.linen", "optax")

# run in a fresh process: argv[1] = JSON list of the command's arguments, argv[2] = a folder
PROBE = r"""
import collections, json, os, sys, time
argv, folder, exit_kind = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
t0 = time.perf_counter()
import jax, sklearn.tree, flax.linen, optax
try:  # gymnax as gailjax imports it: without its renderers' plotting libraries
    import gailjax._gymnax
except ImportError:  # a baseline from before gailjax._gymnax
    import gymnax
t1 = time.perf_counter()
from jax import monitoring
events = collections.Counter()
def listen(event, duration, **kwargs):
    events[event.rsplit("/", 1)[-1]] += duration
monitoring.register_event_duration_secs_listener(listen)
from gailjax import cli
t2 = time.perf_counter()
assert cli.main([*argv, "--out", os.path.join(folder, "first")]) == 0
t3 = time.perf_counter()
first = dict(events)
events.clear()
assert cli.main([*argv, "--out", os.path.join(folder, "second")]) == 0
t4 = time.perf_counter()
print(json.dumps({
    "dependencies_import": t1 - t0, "gailjax_import": t2 - t1, "first_call": t3 - t2,
    "second_call": t4 - t3, "first_call_events": first, "second_call_events": dict(events),
    "end": time.time(),
}), flush=True)
if exit_kind == "console":  # the command's own exit: gailjax.cli.console after a main
    cli.main = lambda: 0      # that has nothing left to do
    cli.console()
"""


def _env(cache_dir: Path, code: Path | None = None) -> dict:
    env = {**os.environ, "GAILJAX_CACHE_DIR": str(cache_dir), "PYTHONDONTWRITEBYTECODE": "1"}
    if code is not None:  # another checkout's gailjax (a baseline)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(code), env.get("PYTHONPATH")]))
    return env


def wall(argv: list[str], cache_dir: Path, out: Path, code: Path | None = None) -> float:
    started = time.perf_counter()
    subprocess.run(  # from the output's folder: `-m` puts the working folder first on the path
        [sys.executable, "-m", "gailjax", *argv, "--out", str(out)],
        env=_env(cache_dir, code),
        cwd=out.parent,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - started


def python_start() -> float:
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - started


def probe(argv: list[str], cache_dir: Path, folder: Path, exit_kind: str) -> dict:
    run = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(argv), str(folder), exit_kind],
        env=_env(cache_dir),
        cwd=folder.parent,
        check=True,
        capture_output=True,
        text=True,
    )
    ended = time.time()
    parts = json.loads(run.stdout.strip().splitlines()[-1])
    parts["exit"] = ended - parts.pop("end")
    return parts


COMMANDS = {
    "default": lambda env: ["extract"],
    "gail": lambda env: ["extract", "--algo", "gail", "--all-options", "--env", env],
}


def measure(name: str, argv: list[str], repeats: int, baseline: Path | None) -> dict:
    baseline_warm = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache_dir = tmp / "cache"
        cold = wall(argv, cache_dir, tmp / "cold")
        if baseline is not None:  # its own programs into the cache, then the two alternated
            wall(argv, cache_dir, tmp / "baseline-fill", baseline)
        warm = []
        for i in range(repeats):
            warm.append(wall(argv, cache_dir, tmp / f"warm{i}"))
            if baseline is not None:
                baseline_warm.append(wall(argv, cache_dir, tmp / f"base{i}", baseline))
        usual = probe(argv, cache_dir, tmp / "usual", "usual")
        fast = probe(argv, cache_dir, tmp / "console", "console")
    start = min(python_start() for _ in range(3))
    floor = start + usual["dependencies_import"] + usual["second_call"]
    return {
        "command": name,
        "argv": argv,
        "cold": cold,
        "warm": warm,
        "warm_median": statistics.median(warm),
        "baseline": None if baseline is None else str(baseline),
        "baseline_warm": baseline_warm,
        "python_start": start,
        "parts": usual,
        "exit_console": fast["exit"],
        "floor": floor,
    }


def report(r: dict) -> None:
    p, events = r["parts"], r["parts"]["first_call_events"]
    print(f"\n`gailjax {' '.join(r['argv'])}`")
    print(f"  cold wall (empty cache)         {r['cold']:6.2f} s")
    warm = ", ".join(f"{w:.2f}" for w in r["warm"])
    print(f"  warm wall, median               {r['warm_median']:6.2f} s  ({warm})")
    if r["baseline_warm"]:
        base = ", ".join(f"{w:.2f}" for w in r["baseline_warm"])
        print(f"  warm wall, {r['baseline']}: median {statistics.median(r['baseline_warm']):.2f} s")
        print(f"    ({base}; alternated with the runs above)")
    print("  the parts, one warm process:")
    print(f"    Python's start                {r['python_start']:6.2f} s")
    print(f"    import {', '.join(DEPENDENCIES):<22} {p['dependencies_import']:6.2f} s")
    print(f"    import gailjax.cli            {p['gailjax_import']:6.2f} s")
    print(f"    the command, first call       {p['first_call']:6.2f} s, of which")
    for key, label in (
        ("jaxpr_trace_duration", "tracing"),
        ("jaxpr_to_mlir_module_duration", "lowering"),
        ("backend_compile_duration", "compiling (or loading)"),
        ("cache_retrieval_time_sec", "  loads from the cache"),
    ):
        print(f"      {label:<27} {events.get(key, 0.0):6.2f} s")
    print(f"    the command again, same process {p['second_call']:4.2f} s  (nothing to compile)")
    print(f"    exit, the usual teardown      {p['exit']:6.2f} s")
    print(f"    exit, gailjax.cli.console     {r['exit_console']:6.2f} s")
    print(f"  floor (start + dependencies + second call): {r['floor']:.2f} s")


def tables(results: list[dict]) -> list[dict]:
    """One table: each command's wall times and the parts of one warm process, in seconds."""
    columns = ["seconds", *(f"`gailjax {' '.join(r['argv'])}`" for r in results)]

    def line(label, cell):
        return [label, *(cell(r) for r in results)]

    def event(key):
        return lambda r: f"{r['parts']['first_call_events'].get(key, 0.0):.2f}"

    def baseline(r):
        if not r["baseline_warm"]:
            return "-"
        return f"{statistics.median(r['baseline_warm']):.2f} ({r['baseline']})"

    rows = [
        line("cold wall (empty cache)", lambda r: f"{r['cold']:.2f}"),
        line(
            "warm wall, median (runs)",
            lambda r: f"{r['warm_median']:.2f} ({', '.join(f'{w:.2f}' for w in r['warm'])})",
        ),
        line("warm wall of --baseline, median, alternated", baseline),
        line("Python's start", lambda r: f"{r['python_start']:.2f}"),
        line(
            f"import {', '.join(DEPENDENCIES)}",
            lambda r: f"{r['parts']['dependencies_import']:.2f}",
        ),
        line("import gailjax.cli", lambda r: f"{r['parts']['gailjax_import']:.2f}"),
        line("the command, first call", lambda r: f"{r['parts']['first_call']:.2f}"),
        line("of which tracing", event("jaxpr_trace_duration")),
        line("of which lowering", event("jaxpr_to_mlir_module_duration")),
        line("of which compiling (or loading)", event("backend_compile_duration")),
        line("of which loads from the cache", event("cache_retrieval_time_sec")),
        line("the command again, same process", lambda r: f"{r['parts']['second_call']:.2f}"),
        line("exit, the usual teardown", lambda r: f"{r['parts']['exit']:.2f}"),
        line("exit, gailjax.cli.console", lambda r: f"{r['exit_console']:.2f}"),
        line("floor (start + dependencies + second call)", lambda r: f"{r['floor']:.2f}"),
    ]
    if not any(r["baseline_warm"] for r in results):
        rows = [row for row in rows if not row[0].startswith("warm wall of --baseline")]
    return [
        record.table(
            "Where a command's wall time goes, in seconds (fresh processes, a fresh compilation "
            "cache; the parts from one more process with the warm cache)",
            columns,
            rows,
        )
    ]


def _expanded(commands: str, parser):
    """``(name, argv-of-env)`` per command; ``envs`` stands for ``gailjax extract --env E``
    (no other flag) on every JAX-native shipped environment."""
    from gailjax import envs

    out = []
    for name in commands.split(","):
        if name == "envs":
            for env in (*envs.ENV_NAMES, *envs.CONTINUOUS_ENV_NAMES):
                out.append((f"extract --env {env}", lambda _, e=env: ["extract", "--env", e]))
        elif name in COMMANDS:
            out.append((name, COMMANDS[name]))
        else:
            parser.error(f"--commands: expected names from {(*COMMANDS, 'envs')}, got {name!r}")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--commands",
        default="default,gail",
        help="comma-separated: default (the README's extract), gail (--algo gail "
        "--all-options), envs (`gailjax extract --env E` on every JAX-native shipped env)",
    )
    parser.add_argument("--env", default="MountainCar-v0", help="the GAIL command's environment")
    parser.add_argument("--repeats", type=int, default=3, help="warm runs per command")
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="another checkout (e.g. a git worktree of an earlier commit): its warm runs "
        "alternate with this one's",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)

    results = []
    for name, argv_of in _expanded(args.commands, parser):
        results.append(measure(name, argv_of(args.env), args.repeats, args.baseline))
        report(results[-1])
    record.save(args.out, "cold_start", {"results": results}, tables(results), argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
