"""``gailjax sweep``: a grid run into a store folder, resumable, then its tables."""

from __future__ import annotations

import argparse

from gailjax.commands import INTERRUPTED, say, tables
from gailjax.errors import GailjaxError
from gailjax.files import prepare_output_folder


def run(args) -> int:
    from gailjax.sweep import Store
    from gailjax.sweep.config import grid_from_file, preset
    from gailjax.sweep.runner import run_grid
    from gailjax.sweep.store import check_settings
    from gailjax.sweep.tasks import sweep_settings

    grid_runs, settings = preset(args.preset) if args.preset else grid_from_file(args.grid)
    prepare_output_folder(args.out)
    store = Store(args.out)
    # rows made with other settings are refused, not counted as finished (run_grid checks
    # again, under the folder's lock)
    check_settings(store, sweep_settings(settings["n_eval_episodes"], settings["gail"]))
    keys = {s.key for s in grid_runs}
    done = len(store.finished_keys() & keys)
    say(f"sweep: {len(grid_runs)} runs, {done} already finished in {store.path}")
    if args.workers < 1:
        raise GailjaxError(f"--workers: expected >= 1, got {args.workers}")
    if args.group_size < 1:
        raise GailjaxError(f"--group-size: expected >= 1, got {args.group_size}")
    if args.address is not None and args.engine != "ray":
        raise GailjaxError("--address: only with --engine ray")
    try:
        ran = run_grid(
            grid_runs,
            store,
            n_eval_episodes=settings["n_eval_episodes"],
            workers=args.workers,
            group_size=args.group_size,
            lockstep=not args.sequential,
            engine=args.engine,
            address=args.address,
            **settings["gail"],
        )
    except KeyboardInterrupt:  # Ctrl-C: every finished run is in the store, durably
        stored = len(store.finished_keys() & keys)
        say(
            f"gailjax sweep: interrupted; {stored} of {len(grid_runs)} runs stored in "
            f"{store.path}, run the same command to resume"
        )
        return INTERRUPTED
    say(f"sweep: ran {ran} runs")
    others = len(store.finished_keys() - keys)
    if others:
        say(
            f"sweep: the tables also hold {others} rows of {store.path} that are not runs of "
            "this grid (another grid swept into this folder, with the same settings)"
        )
    failed = store.failed().keys() & keys
    code = tables.run(argparse.Namespace(dir=args.out)) if store.rows() else 0
    if failed:
        say(
            f"sweep: {len(failed)} runs failed (their errors and tracebacks: "
            f"{store.errors_path}); run the same command again to retry them"
        )
        return 1
    return code
