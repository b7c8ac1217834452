"""``gailjax extract``: the main job from its flags, its result printed and saved (and
``--refine``, ``--report``)."""

from __future__ import annotations

import dataclasses

from gailjax.checks import check_episodes, check_seed
from gailjax.commands import indent, say
from gailjax.commands.report import write_report
from gailjax.errors import GailjaxError, GailjaxSettingError
from gailjax.files import prepare_output_folder
from gailjax.settings import ALGORITHM_INFO, FLAG_FIELDS

# what scikit-learn imports and an extraction never uses: pandas (its DataFrame support;
# gailjax hands it numpy arrays), imported on first use if anyone reads it (gailjax._lazy)
SKLEARN_UNUSED = ("pandas",)


def config_from_args(args):
    """``(Algorithm, config)`` for ``--algo`` from the config flags given. A bad value is an
    error naming the flag; a flag of another algorithm is ignored with a warning."""
    from gailjax.cli import config_fields
    from gailjax.job import resolve

    algo = ALGORITHM_INFO[args.algo]
    own = {f.name for f in dataclasses.fields(algo.config)}
    given = {name for name in config_fields() if name in vars(args)}
    foreign = sorted(given - own)
    if args.all_options and args.algo != "gail":
        foreign.insert(0, "all_options")
    if foreign:
        flags = ", ".join(f"--{n.replace('_', '-')}" for n in foreign)
        say(f"warning: {flags}: not a setting of --algo {args.algo}; ignored (see --help)")
    settings = {name: getattr(args, name) for name in given if name in own}
    if args.all_options:
        settings.update(dict.fromkeys(FLAG_FIELDS, True))
    try:
        return resolve(algo.name, None, settings)
    except GailjaxSettingError as err:
        raise GailjaxError(f"--{err.name.replace('_', '-')}: {err.reason}") from None


def _extract_env(args):
    """--env as an environment, checked before any work (and --refine's need of a JAX one)."""
    from gailjax import envs
    from gailjax.host import JAX_ONLY, require_jax

    env = envs.make(args.env)
    if args.algo in JAX_ONLY:
        require_jax(env, args.algo, JAX_ONLY[args.algo])
    if args.refine:
        require_jax(env, "--refine", JAX_ONLY["refine"], "extract without --refine")
    return env


def run(args) -> int:
    from gailjax._lazy import _deferred

    with _deferred(SKLEARN_UNUSED):  # ~0.3 s of every extract's start (-X importtime)
        import sklearn.tree  # noqa: F401
    from gailjax import job

    check_seed(args.seed, "--seed")
    check_episodes(args.n_eval_episodes, "--n-eval-episodes")
    algo, config = config_from_args(args)
    env = _extract_env(args)
    out = args.out or job.default_folder(args.env, algo, config.depth, args.seed)
    prepare_output_folder(out)  # before the work, not after it
    say(f"extracting a depth-{config.depth} tree with {args.algo} (expert: {args.expert}) ...")
    result = job.extract(
        env,
        args.expert,
        config,
        seed=args.seed,
        n_eval_episodes=args.n_eval_episodes,
        vecnormalize=args.vecnormalize,
        tolerance=args.tolerance,
    )
    _print_result(result)
    extra, unrefined = None, None
    if args.refine:  # what the user asked for is the result: the refined tree
        unrefined = result
        refinement, result = _refine(args, result)
        extra = {"refinement": refinement}
    job.save(result, out, extra=extra, unrefined=unrefined)
    also = " (the tree before refinement: unrefined_tree.json, unrefined_rules.txt)"
    print(
        f"\nwrote {out}/results.json, tree.json, tree.pkl (scikit-learn) and rules.txt"
        f"{also if unrefined else ''} in {result.seconds:.1f} s"
    )
    if args.report:
        write_report(
            result.to_dict(),
            result.extraction.tree,
            result.expert,
            out / "report",
            result.evaluated,
            unrefined=(unrefined.extraction.tree, extra["refinement"]) if unrefined else None,
        )
    return 0


# how each fidelity definition reads in the printed result (gailjax.metrics.FIDELITY_DEFINITIONS)
_DEFINITION_LINES = {
    "exact": "the tree's action equals the expert's",
    "tolerance": "the tree's action within {tolerance:g} x the action range of the expert's "
    "(every action dimension)",
}


def _print_result(result) -> None:
    ex, record = result.extraction, result.record
    print()
    print(
        f"Decision tree ({ex.algorithm}, depth <= {ex.config['depth']}, "
        f"{ex.arrays.n_leaves} leaves) for {result.env.name}, from the {result.expert.name}:"
    )
    print(indent(result.rules))
    print()
    print(f"reward (tree)            {record.reward}")
    print(f"reward (expert)          {record.expert_reward}")
    definition = _DEFINITION_LINES[record.fidelity_definition]
    print(f"fidelity definition      {definition.format(tolerance=record.fidelity_tolerance)}")
    print(
        f"fidelity, expert states  {record.fidelity_expert_states:.2%} "
        f"({record.n_test_pairs} pairs of {record.n_test_episodes} expert test episodes)"
    )
    if record.fidelity_shifted_pairs is not None:
        print(
            f"fidelity, shifted pairs  {record.fidelity_shifted_pairs:.2%} (on the test set's "
            "(s_t+1, a_t) pairs, as the original code measured it)"
        )
    print(f"fidelity, tree's states  {record.fidelity_own_states:.2%}")
    if record.mean_abs_error_expert_states is not None:  # measured where the space has it
        print(
            f"mean |action error|      {record.mean_abs_error_expert_states:.4g} on expert states, "
            f"{record.mean_abs_error_own_states:.4g} on the tree's states"
        )
        print(
            f"R^2 of the actions       {record.r2_expert_states:.3f} on expert states, "
            f"{record.r2_own_states:.3f} on the tree's states"
        )
    print(
        f"trajectory similarity    {record.trajectory_similarity:.4g} (mean per-feature "
        "Wasserstein-1 distance, expert vs tree states; 0 = same)"
    )
    print(f"expert pairs (final)     {ex.n_expert_pairs}")
    print(f"pruning                  {_pruning_line(ex.config)}")
    if ex.algorithm != "bc":
        trail = ", ".join(f"{c.label}: {c.reward.mean:.1f}" for c in ex.candidates)
        print(f"selected tree            {ex.config['selected']} (selection returns: {trail})")


def _pruning_line(config: dict) -> str:
    """``ccp_alpha auto -> 0.0042 (of 4 prunings scored ...)`` or ``ccp_alpha 0.013``."""
    chosen = config.get("ccp_alpha_chosen")
    if config.get("ccp_alpha") != "auto":
        return f"ccp_alpha {config.get('ccp_alpha')}"
    line = f"ccp_alpha auto -> {chosen:.4g}"
    candidates = config.get("pruning_candidates") or []
    if candidates:
        line += (
            f" (of {len(candidates)} prunings of its fit, scored on "
            f"{config.get('pruning_episodes')} selection episodes: "
            + ", ".join(
                f"{c['n_leaves']} {'leaf' if c['n_leaves'] == 1 else 'leaves'} {c['reward']:.1f}"
                for c in candidates
            )
            + ")"
        )
    return line


def _refine(args, result):
    """``--refine``: refine the extracted tree and print before/after; returns the
    refinement's record and the result with the refined tree in place of the extracted one
    (its tree, arrays and evaluation: what ``tree.json``, ``report``, ``export`` and
    ``to_gymnasium_policy`` then use)."""
    import time

    from gailjax import refinement, trees

    env, expert, extraction, evaluated = (
        result.env,
        result.expert,
        result.extraction,
        result.evaluated,
    )
    say("refining the thresholds for return ...")
    started = time.perf_counter()
    refined = refinement.refine(
        env,
        extraction,
        expert,
        seed=args.seed,
        n_eval_episodes=args.n_eval_episodes,
        test_set=evaluated.test_set,  # the extract's own: "before" repeats its record
        tolerance=result.tolerance,  # continuous actions: the extract's fidelity tolerance
    )
    seconds = time.perf_counter() - started
    rules = trees.rules(refined.arrays, env.feature_names, env.action_names)
    print(f"\nRefined tree (same structure, {seconds:.1f} s):")
    print(indent(rules))
    for label, record in (("before", refined.before), ("after", refined.after)):
        print(
            f"refinement {label:<7}       reward {record.reward.mean:.2f} +- "
            f"{record.reward.std:.2f}, fidelity expert states {record.fidelity_expert_states:.2%}"
            f", tree's states {record.fidelity_own_states:.2%}"
        )
    print(f"refinement chose         {refined.selected}")
    extraction = dataclasses.replace(extraction, tree=refined.tree, arrays=refined.arrays)
    as_refined = dataclasses.replace(
        result, extraction=extraction, evaluated=refined.evaluated, seconds=result.seconds + seconds
    )
    return {
        "config": refined.config,
        "selected": refined.selected,
        "selection_returns": refined.selection_returns,
        "before": refined.before.to_dict(),
        "after": refined.after.to_dict(),
        "rules": rules,
        "history": list(refined.history),
        "seconds": seconds,
    }, as_refined
