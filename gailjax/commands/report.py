"""``gailjax report``: an extract's folder evaluated again and written as the insight report."""

from __future__ import annotations

from pathlib import Path

from gailjax.checks import check_episodes, check_seed
from gailjax.commands import say
from gailjax.errors import GailjaxError
from gailjax.files import prepare_output_folder


def run(args) -> int:
    from gailjax import envs, job, protocol

    results = job.load_results(args.results_dir)
    where = args.results_dir / "results.json"
    if not isinstance(results["evaluation"], dict):
        raise GailjaxError(f"RESULTS_DIR: evaluation in {where} is not a table of settings")
    if args.n_episodes is not None:
        check_episodes(args.n_episodes, "--n-episodes")
    else:  # the extract's count, from a file anyone may have written: checked before the work
        check_episodes(
            results["evaluation"].get("n_episodes"),
            f"RESULTS_DIR: evaluation.n_episodes in {where}",
        )
    if args.trust_pickle and not (args.results_dir / "tree.json").exists():
        pickled = args.results_dir / "tree.pkl"
        say(f"warning: unpickling {pickled} (--trust-pickle): it can run code")
    tree = job.read_tree(args.results_dir, args.trust_pickle)
    env = envs.make(results["env"])
    # a tree from a shared folder acts in the env's actions, or is refused before any work
    read = "tree.json" if (args.results_dir / "tree.json").exists() else "tree.pkl"
    env.action_space.check_tree(tree, env.name, source=str(args.results_dir / read))
    expert = job.expert_of(results, env)
    evaluation = dict(results["evaluation"])
    if args.n_episodes is not None:
        evaluation["n_episodes"] = check_episodes(args.n_episodes, "--n-episodes")
    if args.seed is not None:
        evaluation["seed"] = check_seed(args.seed, "--seed")
    results = {**results, "evaluation": evaluation}
    say(f"evaluating over {evaluation['n_episodes']} episodes ...")
    # the same protocol call as the extract's: with its seed and episodes, the same numbers
    evaluated = protocol.evaluate_tree(
        env,
        expert,
        tree,
        seed=evaluation["seed"],
        n_episodes=evaluation["n_episodes"],
        pairing=results["config"].get("pairing", "state"),
        tolerance=evaluation.get("tolerance"),
    )
    out = prepare_output_folder(args.out or args.results_dir / "report")
    write_report(results, tree, expert, out, evaluated, unrefined=_unrefined(args, results))
    return 0


def _unrefined(args, results: dict):
    """A refined folder's tree before refinement and the refinement's record (``None`` for a
    folder without unrefined_tree.json), read as data like tree.json."""
    from gailjax import trees
    from gailjax.files import read_json

    path = args.results_dir / "unrefined_tree.json"
    if not path.exists() or not isinstance(results.get("refinement"), dict):
        return None
    tree = trees.tree_from_json(read_json(path, "RESULTS_DIR"), source=str(path))
    return tree, results["refinement"]


def write_report(results: dict, tree, expert, out: Path, evaluated, unrefined=None) -> None:
    """The one report path of `extract --report` and `report`: an evaluation made by the
    protocol, written out (the report evaluates nothing itself); ``unrefined``: a refined
    tree's tree before refinement and its refinement record, shown beside it."""
    from gailjax.report import write_report_for_tree

    page = write_report_for_tree(
        tree,
        results["env"],
        expert,
        {
            "expert_spec": results["expert"]["spec"],
            **results["config"],
            "evaluation_seed": results["evaluation"]["seed"],
        },
        out,
        evaluated,
        algorithm=results["algorithm"],
        unrefined=unrefined,
    )
    print(f"wrote the report to {out}/ (open {page})")
