"""``gailjax train-expert``: a DQN or TD3 expert trained and saved with its metadata."""

from __future__ import annotations

from gailjax.checks import MAX_TRAINING_STEPS, check_count, check_seed
from gailjax.errors import GailjaxError
from gailjax.files import prepare_output_file


def run(args) -> int:
    from gailjax.experts import zoo

    if args.seed is not None:
        check_seed(args.seed, "--seed")  # as extract's: before the work
    if args.out.suffix != ".msgpack":
        raise GailjaxError(f"--out: expert files end in .msgpack, got {str(args.out)!r}")
    overrides = {}
    if args.total_steps is not None:
        overrides["total_steps"] = check_count(
            args.total_steps, "--total-steps", MAX_TRAINING_STEPS, "environment steps"
        )
    prepare_output_file(args.out)  # before the training, not after it
    meta = zoo.train_and_save(args.env, args.out, args.seed, progress=True, **overrides)
    ev = meta["evaluation"]
    print(
        f"{args.env}: trained in {meta['training']['seconds']:.1f} s; return over "
        f"{ev['n_episodes']} episodes {ev['mean']:.2f} +- {ev['std']:.2f} "
        f"(min {ev['min']:g}, max {ev['max']:g})"
    )
    print(f"wrote {args.out} and {zoo.metadata_path(args.out)}")
    return 0
