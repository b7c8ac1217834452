"""The main job as one library call: extract a tree, evaluate it by the protocol, save it.

``gailjax extract`` is :func:`extract` then :func:`save`; the Python API and the notebooks
call the same two functions, so the command line adds only parsing and printing::

    result = gj.extract("CartPole-v1", "zoo", gj.BCConfig(depth=2), seed=0)
    print(result.rules)
    result.record.reward, result.record.fidelity_expert_states
    gj.job.save(result, "runs/cartpole")

A saved folder holds ``results.json`` (settings, metrics, rules), ``tree.json`` (the tree as
plain data), ``tree.pkl`` (a scikit-learn estimator, for scikit-learn users) and
``rules.txt``. :func:`load_results` and :func:`read_tree` read a folder back without running
any code from it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import time
from pathlib import Path

from sklearn.tree import DecisionTreeClassifier

from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.algorithms import Algorithm, Extraction, TreeConfig, algorithm, algorithm_of
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.files import prepare_output_folder, read_json, write_atomic
from gailjax.policies import Policy
from gailjax.protocol import Evaluation, EvaluationWithEpisodes
from gailjax.provenance import versions
from gailjax.settings import DEFAULT_ALGORITHM

RESULTS_FIELDS = ("env", "algorithm", "expert", "config", "evaluation")


@dataclasses.dataclass(frozen=True)
class Result:
    """An extraction and its evaluation by the protocol: what ``gailjax extract`` prints and
    saves."""

    env: EnvSpec
    expert: Policy
    # where the expert came from: "zoo", "controller", a file, "sb3:FILE"; None for a Policy
    expert_source: str | None
    vecnormalize: str | None  # an SB3 expert's VecNormalize statistics file, if any
    extraction: Extraction
    evaluated: EvaluationWithEpisodes
    seed: int
    n_eval_episodes: int
    seconds: float
    tolerance: float | None = None  # continuous actions: the fidelity tolerance (of the range)
    # the expert's files (a .msgpack, an SB3 zip and its VecNormalize statistics): each as
    # {"path": absolute, "sha256": ...}, so a report finds them from any folder and refuses
    # an expert that changed since
    expert_files: dict | None = None

    @property
    def expert_spec(self) -> str | None:
        """The old name of :attr:`expert_source` (kept for one release)."""
        return self.expert_source

    @property
    def algorithm(self) -> str:
        return self.extraction.algorithm

    @property
    def record(self) -> Evaluation:
        return self.evaluated.record

    @property
    def rules(self) -> str:
        return trees.rules(self.extraction.arrays, self.env.feature_names, self.env.action_names)

    def to_dict(self) -> dict:
        """``results.json``: plain JSON, everything needed to repeat or report the run."""
        ex = self.extraction
        return {
            "env": self.env.name,
            "algorithm": ex.algorithm,
            "expert": {
                "spec": self.expert_source,  # the results.json key stays "spec"
                "name": self.expert.name,
                "vecnormalize": self.vecnormalize,
                **({} if not self.expert_files else {"files": self.expert_files}),
            },
            "config": ex.config,
            "evaluation": {
                "seed": self.seed,
                "n_episodes": self.n_eval_episodes,
                **({} if self.tolerance is None else {"tolerance": self.tolerance}),
            },
            "metrics": self.record.to_dict(),
            "n_expert_pairs": ex.n_expert_pairs,
            "candidates": [
                {"label": c.label, "reward": None if c.reward is None else c.reward.to_dict()}
                for c in ex.candidates
            ],
            "history": list(ex.history),
            "n_leaves": ex.arrays.n_leaves,
            "feature_names": list(self.env.feature_names),
            "action_names": list(self.env.action_names),
            "rules": self.rules,
            "seconds": self.seconds,
            "versions": versions(),
        }


def unpack_result(obj):
    """``(obj.extraction, obj)`` for a :class:`Result`, else ``(obj, None)``: the one place
    where :func:`~gailjax.refinement.refine`, the report and the exporters tell a Result of
    :func:`extract` from the extraction or tree they take otherwise."""
    if isinstance(obj, Result):
        return obj.extraction, obj
    return obj, None


def resolve(name: str | None, config: TreeConfig | None, settings: dict):
    """``(Algorithm, config)`` from an algorithm name and/or a config, with ``settings``
    replacing fields: a config names its algorithm; a name alone takes that algorithm's
    defaults (:data:`~gailjax.settings.DEFAULT_ALGORITHM`, DAgger, when neither is given)."""
    if config is None:
        algo = algorithm(name or DEFAULT_ALGORITHM)
    else:
        algo = algorithm_of(config)
        if name is not None and name != algo.name:
            raise GailjaxError(
                f"algorithm: {name!r} does not match the config, a {type(config).__name__}"
            )
    return algo, algo.config.build(config, **settings)


def extract(
    env: str | EnvSpec,
    expert: Policy | str,
    config: TreeConfig | None = None,
    *,
    algorithm: str | None = None,
    seed: int = 0,
    n_eval_episodes: int = 100,
    vecnormalize: str | Path | None = None,
    tolerance: float | None = None,
    **settings,
) -> Result:
    """Extract a tree from ``expert`` on ``env`` and evaluate it by :mod:`gailjax.protocol`.

    ``expert`` is a :class:`~gailjax.policies.Policy` or an expert source: ``"zoo"`` (the
    shipped DQN), ``"controller"``, a ``.msgpack`` file from ``gailjax train-expert``, or
    ``"sb3:FILE.zip"`` (a Stable-Baselines3 model, with its ``vecnormalize`` statistics if it
    has them).
    ``config`` is an algorithm's config (:class:`~gailjax.algorithms.BCConfig`,
    ``GAILConfig``, ...), or give ``algorithm="gail"`` and its ``settings`` as keywords.
    The evaluation uses ``seed``'s evaluation and test-set streams over ``n_eval_episodes``
    episodes: no episode the algorithm trained or selected on is measured on. With continuous
    actions, fidelity counts the states where the tree's action is within ``tolerance`` (a
    fraction of the action range, default 10%) of the expert's.
    """
    from gailjax.checks import check_episodes
    from gailjax.experts.zoo import resolve_expert

    algo, config = resolve(algorithm, config, settings)
    n_eval_episodes = check_episodes(n_eval_episodes, "n_eval_episodes")
    env = envs_lib.make(env)
    tolerance = env.action_space.fidelity_tolerance(tolerance, env.name)
    source = expert if isinstance(expert, str) else None
    if source is not None:
        expert = resolve_expert(source, env, vecnormalize=vecnormalize)
    elif vecnormalize is not None:
        raise GailjaxError("vecnormalize: only an expert given as 'sb3:FILE.zip' takes it")
    started = time.perf_counter()
    extraction = run_algorithm(algo, env, expert, config, seed)
    evaluated = protocol.evaluate_tree(
        env, expert, extraction, seed=seed, n_episodes=n_eval_episodes, tolerance=tolerance
    )
    return Result(
        env=env,
        expert=expert,
        expert_source=source,
        vecnormalize=None if vecnormalize is None else str(vecnormalize),
        extraction=extraction,
        evaluated=evaluated,
        seed=seed,
        n_eval_episodes=n_eval_episodes,
        seconds=time.perf_counter() - started,
        tolerance=tolerance,
        expert_files=_expert_files(source, vecnormalize),
    )


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _source_path(source: str) -> Path | None:
    """The file an expert source names, if it names one."""
    from gailjax.experts.zoo import SB3_PREFIX

    if source.startswith(SB3_PREFIX):
        return Path(source[len(SB3_PREFIX) :])
    return Path(source) if source.endswith(".msgpack") else None


def _expert_files(source: str | None, vecnormalize) -> dict | None:
    named = {"expert": None if source is None else _source_path(source)}
    if vecnormalize is not None:
        named["vecnormalize"] = Path(vecnormalize)
    files = {
        role: {"path": str(path.resolve()), "sha256": _sha256(path)}
        for role, path in named.items()
        if path is not None and path.is_file()
    }
    return files or None


def expert_of(results: dict, env):
    """The expert a saved ``results.json`` was extracted with, resolved again: a relative file
    is looked up where it was when the extraction ran (the recorded absolute path) if it is not
    found from here, and a file whose contents changed since is refused (its numbers would
    silently describe another expert)."""
    from gailjax.experts.zoo import SB3_PREFIX, resolve_expert

    recorded = results["expert"]
    source, vecnormalize = recorded["spec"], recorded.get("vecnormalize")
    if source is None:
        raise GailjaxError(
            "RESULTS_DIR: this run's expert was a Python object, not a spec gailjax can load "
            "again ('zoo', 'controller', a .msgpack file or sb3:FILE.zip)"
        )
    files = recorded.get("files") or {}
    given = {"expert": _source_path(source), "vecnormalize": vecnormalize and Path(vecnormalize)}
    found = {}
    for role, path in given.items():
        if path is None:
            continue
        entry = files.get(role)
        if not Path(path).exists() and entry is not None:
            path = Path(entry["path"])
        if entry is not None and Path(path).is_file() and _sha256(Path(path)) != entry["sha256"]:
            # nothing about the file there now (the record may name any file): only the record
            raise GailjaxError(
                f"expert: {path} changed since this run was extracted (its sha256 is not the "
                f"{entry['sha256'][:12]}... recorded); its numbers would describe another "
                "expert. Restore the file, or run the extract again"
            )
        found[role] = path
    if "expert" in found:
        source = (SB3_PREFIX if source.startswith(SB3_PREFIX) else "") + str(found["expert"])
    return resolve_expert(source, env, vecnormalize=found.get("vecnormalize"))


def run_algorithm(algo: Algorithm, env: EnvSpec, expert: Policy, config, seed: int):
    """The extraction alone (no evaluation): the algorithm's own function with its config."""
    return algo.run(env, expert, config, seed=seed)


def default_folder(env: str, algo: Algorithm | str, depth: int, seed: int) -> Path:
    name = algo if isinstance(algo, str) else algo.name
    return Path("runs") / f"{env}-{name}-depth{depth}-seed{seed}"


def save(
    result: Result, out: str | Path, extra: dict | None = None, unrefined: Result | None = None
) -> list[Path]:
    """Write the result's folder (each file atomically), with ``extra`` fields added to
    results.json (e.g. a refinement); returns the files written. ``unrefined``: the result
    before a refinement (``result`` holds the refined tree, which is the folder's tree), kept
    beside it as ``unrefined_tree.json`` and ``unrefined_rules.txt``."""
    out = prepare_output_folder(Path(out))
    files = {
        "results.json": json.dumps({**result.to_dict(), **(extra or {})}, indent=2).encode(),
        "tree.json": json.dumps(trees.tree_to_json(result.extraction.tree)).encode(),
        "tree.pkl": pickle.dumps(result.extraction.tree),
        "rules.txt": (result.rules + "\n").encode(),
    }
    if unrefined is not None:
        tree = unrefined.extraction.tree
        files["unrefined_tree.json"] = json.dumps(trees.tree_to_json(tree)).encode()
        files["unrefined_rules.txt"] = (unrefined.rules + "\n").encode()
    for name, data in files.items():
        write_atomic(out / name, data)
    return [out / name for name in files]


def load_results(folder: str | Path) -> dict:
    """``results.json`` of a saved folder, checked for the fields a report needs."""
    path = Path(folder) / "results.json"
    if not path.exists():
        raise GailjaxFileNotFoundError(
            f"RESULTS_DIR: {path} not found; point at an output folder of `gailjax extract`"
        )
    results = read_json(path, "RESULTS_DIR")
    missing = [k for k in RESULTS_FIELDS if not isinstance(results, dict) or k not in results]
    if missing:
        raise GailjaxError(
            f"RESULTS_DIR: {path} has no {missing}; it was not written by this version's "
            "`gailjax extract` (run the extract again)"
        )
    return results


def read_tree(folder: str | Path, trust_pickle: bool = False) -> DecisionTreeClassifier:
    """The tree of a saved folder: tree.json (plain data), or with ``trust_pickle`` a
    tree.pkl (a pickle runs code while it loads: only for files you trust)."""
    folder = Path(folder)
    json_path, pickle_path = folder / "tree.json", folder / "tree.pkl"
    if json_path.exists():
        return trees.tree_from_json(read_json(json_path, "RESULTS_DIR"), source=str(json_path))
    if not pickle_path.exists():
        raise GailjaxFileNotFoundError(
            f"RESULTS_DIR: neither {json_path} nor {pickle_path} found; point at an output "
            "folder of `gailjax extract`"
        )
    if not trust_pickle:
        raise GailjaxError(
            f"RESULTS_DIR: {folder} has a tree.pkl but no tree.json. Reading a pickle runs any "
            "code it contains; pass --trust-pickle only if you trust whoever wrote the file, or "
            "run the extract again (it writes tree.json)"
        )
    try:
        tree = pickle.loads(pickle_path.read_bytes())
    except Exception as err:  # a damaged pickle fails in many ways
        raise GailjaxError(f"RESULTS_DIR: cannot read {pickle_path} ({err})") from err
    if not isinstance(tree, trees.SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxError(f"RESULTS_DIR: {pickle_path} does not hold a fitted tree")
    return tree
