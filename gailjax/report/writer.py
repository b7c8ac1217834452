"""The report folder: write every file (rules.md, tree.png, state_action.png, trajectories.png,
metrics.json, report.md, report.html) from ONE evaluation by :mod:`gailjax.protocol`.

The report evaluates nothing itself: it is handed a
:class:`~gailjax.protocol.EvaluationWithEpisodes` (the record and the episodes it was measured
on). metrics.json is the record's
:meth:`~gailjax.protocol.Evaluation.to_dict` (numbers rounded for display) plus the tree's
leaf statistics on the expert test set; the plots draw the test set's expert states and the
expert's and the tree's evaluation episodes, which start from the same states.
"""

from __future__ import annotations

import base64
import html
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.files import write_atomic
from gailjax.job import unpack_result
from gailjax.policies import Policy
from gailjax.report import leaf_stats as leaves_lib
from gailjax.report import plots

SIGNIFICANT_DIGITS = 6
FIGURES = ("tree.png", "state_action.png", "trajectories.png")


def number(value: float) -> float:
    """A metric as it is stored and shown: rounded to 6 significant digits, so the text in
    report.md parses back to exactly the value in metrics.json."""
    return float(f"{float(value):.{SIGNIFICANT_DIGITS}g}")


def show(value) -> str:
    """How a stored metric is printed in report.md / report.html."""
    if value is None:
        return "n/a"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{SIGNIFICANT_DIGITS}g}"


def write_report(
    extraction,
    env=None,
    expert: Policy | None = None,
    out_dir=None,
    *,
    evaluated=None,
    n_episodes: int = 100,
) -> Path:
    """Write the insight report of ``extraction`` (an :class:`~gailjax.algorithms.Extraction`)
    into ``out_dir``; returns the path of report.html.

    ``evaluated`` defaults to :func:`gailjax.protocol.evaluate_tree` with the extraction's seed
    and ``n_episodes``. ``write_report(result, out_dir)``: a :class:`~gailjax.job.Result` of
    :func:`gailjax.extract` carries its environment, expert and evaluation (``n_episodes``
    is not used).
    """
    if unpack_result(extraction)[1] is not None:
        return write_report_for_tree(extraction, env, expert, out_dir=out_dir, evaluated=evaluated)
    if evaluated is None:
        evaluated = protocol.evaluate_tree(
            env, expert, extraction, seed=extraction.config["seed"], n_episodes=n_episodes
        )
    return write_report_for_tree(
        extraction.tree,
        env,
        expert,
        extraction.config,
        out_dir,
        evaluated,
        algorithm=extraction.algorithm,
    )


def write_report_for_tree(
    tree,
    env=None,
    expert: Policy | None = None,
    config: Mapping[str, Any] | None = None,
    out_dir=None,
    evaluated: protocol.EvaluationWithEpisodes | None = None,
    *,
    algorithm: str | None = None,
    unrefined: tuple | None = None,
) -> Path:
    """Write the insight report of a fitted scikit-learn ``tree`` explaining ``expert`` on
    ``env`` into ``out_dir`` (created if needed); returns the path of report.html.

    Args:
      tree: a fitted ``DecisionTreeClassifier`` (e.g. ``Extraction.tree`` or a ``tree.pkl``),
        or a :class:`~gailjax.job.Result` of :func:`gailjax.extract`, which carries the tree,
        env, expert, config, evaluation and algorithm: ``write_report_for_tree(result,
        out_dir)``.
      env: an environment name or :class:`~gailjax.envs.EnvSpec`.
      expert: the policy the tree explains.
      config: how the tree was made (shown in the report as given).
      evaluated: the tree's evaluation by :func:`gailjax.protocol.evaluate_tree` (or one entry
        of :func:`gailjax.protocol.evaluate_trees`).
      algorithm: the extraction algorithm's name (default ``"tree"``).
      unrefined: ``tree`` is a refined tree: ``(unrefined tree, refinement record)``, the
        tree before refinement and the refinement's ``before`` / ``after`` records
        (results.json's ``refinement``); the report shows both trees' rules and numbers.
    """
    extraction, result = unpack_result(tree)
    if result is not None:  # write_report_for_tree(result, out_dir): out_dir in env's place
        if out_dir is None:
            out_dir, env = env, None
        if env is not None or expert is not None or config is not None:
            raise GailjaxTypeError(
                "write_report_for_tree(result, out_dir): a Result carries its env, expert and "
                "config; give only the folder"
            )
        tree, env, expert, config = extraction.tree, result.env, result.expert, extraction.config
        evaluated = result.evaluated if evaluated is None else evaluated
        algorithm = extraction.algorithm if algorithm is None else algorithm
    given = {"env": env, "expert": expert, "config": config, "out_dir": out_dir}
    missing = [name for name, value in given.items() if value is None]
    if missing:
        raise GailjaxTypeError(f"write_report_for_tree: {', '.join(missing)} not given")
    algorithm = "tree" if algorithm is None else algorithm
    env = envs_lib.make(env)
    _check_inputs(tree, env, evaluated)
    if unrefined is not None:
        _check_inputs(unrefined[0], env, evaluated)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    arrays = trees.compile_tree(tree)
    leaf_list = trees.leaves(arrays, env.feature_names)
    numbers = _numbers(arrays, leaf_list, env, evaluated)
    write_atomic(out_dir / "metrics.json", (json.dumps(numbers, indent=2) + "\n").encode())

    title = f"{algorithm} tree for {env.name} ({arrays.n_leaves} leaves)"
    rules_text = trees.rules(arrays, env.feature_names, env.action_names, numbered=True)
    rules_md = _rules_markdown(title, rules_text, leaf_list, numbers, env)
    write_atomic(out_dir / "rules.md", rules_md.encode())
    _plots(tree, arrays, env, expert, evaluated, numbers, title, out_dir)
    settings = {
        "environment": env.name,
        "algorithm": algorithm,
        "expert": expert.name,
        **{str(k): v for k, v in config.items()},
    }
    sections = _sections(title, settings, rules_text, leaf_list, numbers, env)
    if unrefined is not None:
        sections[4:4] = _refinement_sections(tree, *unrefined, env)
    write_atomic(out_dir / "report.md", _render_markdown(sections).encode())
    html_path = out_dir / "report.html"
    write_atomic(html_path, _render_html(sections, out_dir).encode())
    return html_path


def _check_inputs(tree, env, evaluated) -> None:
    if not isinstance(tree, trees.SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxTypeError(
            f"tree: expected a fitted DecisionTreeClassifier or DecisionTreeRegressor, got "
            f"{type(tree)}"
        )
    if not isinstance(evaluated, protocol.EvaluationWithEpisodes):
        raise GailjaxTypeError(
            "evaluated: expected a gailjax.protocol.EvaluationWithEpisodes, got "
            f"{type(evaluated).__name__}"
        )
    if tree.n_features_in_ != env.obs_dim:
        raise GailjaxError(
            f"tree: fitted on {tree.n_features_in_} features, {env.name} has {env.obs_dim}"
        )
    env.action_space.check_tree(tree, env.name)  # its actions are the environment's


def _numbers(arrays, leaf_list, env, evaluated) -> dict:
    """metrics.json: the protocol's record, rounded, and each leaf's share of the expert test
    set's states and how often the expert agrees there."""
    test_set, record = evaluated.test_set, evaluated.record
    mask = np.asarray(test_set.mask)
    expert_states = np.asarray(test_set.obs, np.float32)[mask]
    expert_actions = np.asarray(test_set.actions)[mask]
    # "agrees" as the action space defines it (a box: within the record's tolerance)
    tolerance = env.action_space.absolute_tolerance(record.fidelity_tolerance)
    leaf_stats = leaves_lib.leaf_statistics(
        arrays, leaf_list, expert_states, expert_actions, tolerance, env.action_space
    )
    return {
        **_rounded(record.to_dict()),
        "n_episodes": record.reward.n_episodes,
        "n_leaves": arrays.n_leaves,
        "n_expert_states": int(expert_states.shape[0]),
        "leaves": [
            {
                "leaf": s["leaf"],
                "action": s["action"],
                "n_states": s["n_states"],
                "share": number(s["share"]),
                "agreement": None if s["agreement"] is None else number(s["agreement"]),
            }
            for s in leaf_stats
        ],
    }


def _plots(tree, arrays, env, expert, evaluated, numbers, title, out_dir: Path) -> None:
    plots.plot_tree_diagram(tree, env, title, out_dir / "tree.png")
    plots.plot_state_action_map(
        arrays, expert, env, evaluated.test_set, out_dir / "state_action.png"
    )
    plots.plot_trajectories(
        env,
        evaluated.expert_episodes,
        evaluated.tree_episodes,
        numbers["trajectory_similarity_per_feature"],
        out_dir / "trajectories.png",
    )


def _rounded(value):
    """``value`` with every float :func:`number`-rounded (ints, strings, None as they are)."""
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, float):
        return number(value)
    return value


# --- content: one list of sections, rendered to Markdown and to HTML ------------------------------


def _numbers_rows(numbers: dict, env) -> list[tuple[str, str]]:
    reward, expert_reward = numbers["reward"], numbers["expert_reward"]
    rows = [
        ("evaluation episodes (expert and tree each)", show(numbers["n_episodes"])),
        ("expert test set: episodes", show(numbers["n_test_episodes"])),
        *[(f"tree reward {k}", show(reward[k])) for k in ("mean", "std", "min", "max")],
        *[(f"expert reward {k}", show(expert_reward[k])) for k in ("mean", "std", "min", "max")],
        ("fidelity on expert states (fraction)", show(numbers["fidelity_expert_states"])),
        *(
            [("fidelity on shifted (s_t+1, a_t) pairs", show(numbers["fidelity_shifted_pairs"]))]
            if numbers["fidelity_shifted_pairs"] is not None
            else []
        ),
        ("fidelity on the tree's own states (fraction)", show(numbers["fidelity_own_states"])),
        *(
            [
                ("fidelity definition", numbers["fidelity_defined_as"]),
                (
                    "fidelity tolerance (fraction of the action range)",
                    show(numbers["fidelity_tolerance"]),
                ),
                (
                    "mean absolute action error, expert states",
                    show(numbers["mean_abs_error_expert_states"]),
                ),
                (
                    "mean absolute action error, tree's states",
                    show(numbers["mean_abs_error_own_states"]),
                ),
                ("R^2 of the actions, expert states", show(numbers["r2_expert_states"])),
                ("R^2 of the actions, tree's states", show(numbers["r2_own_states"])),
            ]
            if numbers.get("fidelity_tolerance") is not None
            else []
        ),
        (
            "trajectory similarity: mean Wasserstein-1 distance",
            show(numbers["trajectory_similarity"]),
        ),
        *[
            (f"Wasserstein-1 distance, {name}", show(w))
            for name, w in zip(
                env.feature_names, numbers["trajectory_similarity_per_feature"], strict=True
            )
        ],
        ("number of leaves", show(numbers["n_leaves"])),
        ("expert test-set states (valid steps)", show(numbers["n_expert_states"])),
    ]
    return rows


def action_text(env, action) -> str:
    """A leaf's action as the report writes it: its name, or ``torque = -1.73``."""
    return env.action_space.action_text(action)


def _leaf_rows(leaf_list, numbers: dict, env) -> list[tuple[str, ...]]:
    rows = []
    for leaf, stats in zip(leaf_list, numbers["leaves"], strict=True):
        rule = " and ".join(leaf.conditions) or "always"
        rows.append(
            (
                show(stats["leaf"]),
                rule,
                action_text(env, leaf.action),
                show(stats["n_states"]),
                percent(stats["share"]),
                percent(stats["agreement"]),
            )
        )
    return rows


def percent(fraction) -> str:
    """A fraction as a person reads it: ``0.373418`` -> ``37.3%`` (``n/a`` for None); the
    exact value is in metrics.json."""
    return "n/a" if fraction is None else f"{100 * fraction:.1f}%"


def _glance(numbers: dict, env, depth) -> list[tuple[str, str]]:
    """The headline numbers, first: how good, how faithful, how big (exact values in the
    Results table below and in metrics.json)."""
    reward, expert = numbers["reward"], numbers["expert_reward"]
    n = numbers["n_episodes"]
    own = numbers["fidelity_own_states"]
    fidelity = f"{percent(numbers['fidelity_expert_states'])} of the expert's states"
    if own is not None:
        fidelity += f", {percent(own)} of its own"
    within = numbers.get("fidelity_tolerance")
    if within is not None:
        fidelity += f" (within {percent(within)} of the action range)"
    size = f"{numbers['n_leaves']} leaves"
    if depth is not None:
        size += f", depth <= {depth}"
    return [
        (
            "reward",
            f"{reward['mean']:.1f} ± {reward['std']:.1f} (the expert: {expert['mean']:.1f})"
            f" over {n} episodes",
        ),
        ("picks the expert's action on", fidelity),
        ("size", size),
        (
            "visits the expert's states",
            f"Wasserstein-1 {numbers['trajectory_similarity']:.3g} "
            "on average over features (0: the same)",
        ),
    ]


LEAF_HEADER = (
    "leaf",
    "when",
    "tree's action",
    "expert states",
    "share of expert states",
    "expert agrees",
)


def _rules_markdown(title, rules_text, leaf_list, numbers, env) -> str:
    lines = [
        f"# Rules of the {markdown_text(title)}",
        "",
        "Read from the top: a state takes the first branch whose condition holds, otherwise the "
        "`else` branch, until it reaches an action.",
        "",
        *_code_block(rules_text),
        "",
        "## In words",
        "",
    ]
    for leaf, stats in zip(leaf_list, numbers["leaves"], strict=True):
        when = " and ".join(leaf.conditions) or "in every state"
        agree = (
            "no expert state reaches it"
            if stats["agreement"] is None
            else env.action_space.agreement_phrase + f" in {percent(stats['agreement'])} of them"
        )
        action = markdown_text(action_text(env, leaf.action))
        lines.append(
            f"- Leaf {show(stats['leaf'])}: when {markdown_text(when)}, the tree chooses "
            f"**{action}**. {show(stats['n_states'])} of the expert's "
            f"{show(numbers['n_expert_states'])} states reach it; {agree}."
        )
    lines += [
        "",
        f"## Leaves on the expert's states ({show(numbers['n_test_episodes'])} expert test "
        "episodes)",
        "",
        _md_table(LEAF_HEADER, _leaf_rows(leaf_list, numbers, env)),
        "",
    ]
    return "\n".join(lines)


def _sections(title, settings, rules_text, leaf_list, numbers, env) -> list[tuple]:
    """(kind, heading, payload) triples shared by the Markdown and HTML renderers."""
    return [
        ("title", f"Insight report: {title}", None),
        ("glance", "At a glance", _glance(numbers, env, settings.get("depth"))),
        ("code", "Rules", rules_text),
        (
            "table",
            "Leaves on the expert's states",
            (LEAF_HEADER, _leaf_rows(leaf_list, numbers, env)),
        ),
        ("image", "Tree", "tree.png"),
        ("image", "States and actions", "state_action.png"),
        ("image", "Expert and tree trajectories", "trajectories.png"),
        ("table", "Results", (("measure", "value"), _numbers_rows(numbers, env))),
        (
            "table",
            "Configuration",
            (("setting", "value"), [(k, _setting(v)) for k, v in settings.items()]),
        ),
        (
            "text",
            "How these are measured",
            "By gailjax's evaluation protocol (gailjax.protocol): the evaluation episodes and the "
            "expert test set come from key streams of their own, independent of every episode "
            "the algorithm trained or selected on. Reward: the tree's returns over the "
            "evaluation episodes. Fidelity on expert states: the fraction of the expert test "
            "set's (state, action) pairs where the tree picks the expert's action; on the "
            "tree's own states: the same on the states of its evaluation episodes, labelled by "
            "the expert. With continuous actions the tree's action counts as the expert's when "
            "it is within the tolerance (a fraction of the action range) in every action "
            "dimension, and the mean absolute action error and R^2 are shown beside it. "
            "Trajectory similarity: per feature, the Wasserstein-1 distance between "
            "the distributions of states the expert and the tree visit from the same start "
            "states (0 when identical; in the feature's units), and its mean over features. "
            "Leaf statistics and the state-action map use the expert test set.",
        ),
    ]


# the measures the refinement compares, as the report names them: (label, read from a record)
_BEFORE_AFTER = (
    ("tree reward mean", lambda r: r["reward"]["mean"]),
    ("tree reward std", lambda r: r["reward"]["std"]),
    ("fidelity on expert states (fraction)", lambda r: r["fidelity_expert_states"]),
    ("fidelity on the tree's own states (fraction)", lambda r: r["fidelity_own_states"]),
    ("trajectory similarity: mean Wasserstein-1 distance", lambda r: r["trajectory_similarity"]),
)


def _refinement_sections(tree, unrefined_tree, refinement: Mapping[str, Any], env) -> list:
    """The unrefined tree beside the refined one: the refinement's before/after numbers (one
    evaluation of both, on the same episodes) and the rules before refinement."""
    rows = []
    for label, read in _BEFORE_AFTER:
        try:
            before, after = read(refinement["before"]), read(refinement["after"])
        except (KeyError, TypeError):
            continue  # a record without the measure: the row is left out
        rows.append((label, show(before), show(after)))
    leaves = [trees.compile_tree(t).n_leaves for t in (unrefined_tree, tree)]
    rows.append(("number of leaves", show(leaves[0]), show(leaves[1])))
    unrefined_rules = trees.rules(
        trees.compile_tree(unrefined_tree), env.feature_names, env.action_names, numbered=True
    )
    header = ("measure", "before refinement (unrefined_tree.json)", "after (this report's tree)")
    return [
        ("table", "Before and after refinement", (header, rows)),
        ("code", "Rules before refinement", unrefined_rules),
    ]


# Markdown's own markup in a value: backslash-escaped (links, images, code, emphasis, cells)
_MARKDOWN_PUNCTUATION = re.compile(r"([\\`*\[\]|])")
# what would start raw HTML (a tag, comment, autolink) or an entity: written as an entity
_HTML_START = re.compile(r"<(?=[A-Za-z/!?])|&(?=[A-Za-z0-9#])")
_LINE_BREAK = re.compile(r"\r\n|[\r\n\v\f\x85\u2028\u2029]")


def markdown_text(value) -> str:
    """``value`` as report.md and rules.md write any text that is not theirs (a table cell, a
    title, a name from a results folder): what it says, never markup. Line breaks become
    spaces (a value cannot end its table row or start a heading); ``\\ ` * [ ] |`` are
    backslash-escaped (no code, emphasis, link, image or extra cell); a ``<`` that would open
    raw HTML and an ``&`` that would start an entity are written as entities (report.html
    escapes the same text with :func:`html.escape`). Plain text (``pole angle <= 0.5``) is
    unchanged."""
    text = _LINE_BREAK.sub(" ", str(value))
    text = _MARKDOWN_PUNCTUATION.sub(r"\\\1", text)
    return _HTML_START.sub(lambda m: "&lt;" if m.group() == "<" else "&amp;", text)


def _code_block(text: str) -> list[str]:
    """``text`` as a fenced block that none of its lines can close: a fence longer than any
    run of backticks in it."""
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    fence = "`" * max(3, longest + 1)
    return [f"{fence}text", text, fence]


def _setting(value) -> str:
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    return str(value)


def _md_table(header, rows) -> str:
    lines = ["| " + " | ".join(map(markdown_text, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(markdown_text(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _render_markdown(sections) -> str:
    out = []
    for kind, heading, payload in sections:
        if kind == "title":
            out += [f"# {markdown_text(heading)}", ""]
            continue
        out += [f"## {heading}", ""]
        if kind == "table":
            out += [_md_table(*payload), ""]
        elif kind == "glance":
            out += [f"- **{markdown_text(k)}**: {markdown_text(v)}" for k, v in payload] + [""]
        elif kind == "code":
            out += [*_code_block(payload), ""]
        elif kind == "image":
            out += [f"![{heading}]({payload})", ""]
        else:
            out += [markdown_text(payload), ""]
    return "\n".join(out)


STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em;
       color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.7em; text-align: left; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f7f7f7; padding: 1em; overflow-x: auto; }
img { max-width: 100%; border: 1px solid #eee; }
.glance { display: grid; grid-template-columns: repeat(auto-fit, minmax(16em, 1fr)); gap: 0.8em;
          margin: 0.5em 0 1.5em; }
.card { border: 1px solid #ddd; border-radius: 6px; padding: 0.7em 1em; background: #fafafa; }
.card .label { color: #666; font-size: 0.9em; }
.card .value { font-size: 1.15em; margin-top: 0.2em; }
"""


def _render_html(sections, image_dir: Path) -> str:
    e = html.escape
    body = []
    title = ""
    for kind, heading, payload in sections:
        if kind == "title":
            title = heading
            body.append(f"<h1>{e(heading)}</h1>")
            continue
        body.append(f"<h2>{e(heading)}</h2>")
        if kind == "table":
            header, rows = payload
            body.append("<table><thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in header))
            body.append("</tr></thead><tbody>")
            for row in rows:
                cells = "".join(
                    f'<td class="num">{e(c)}</td>' if _is_number(c) else f"<td>{e(c)}</td>"
                    for c in row
                )
                body.append(f"<tr>{cells}</tr>")
            body.append("</tbody></table>")
        elif kind == "glance":
            cards = "".join(
                f'<div class="card"><div class="label">{e(k)}</div>'
                f'<div class="value">{e(v)}</div></div>'
                for k, v in payload
            )
            body.append(f'<div class="glance">{cards}</div>')
        elif kind == "code":
            body.append(f"<pre>{e(payload)}</pre>")
        elif kind == "image":
            data = base64.b64encode((image_dir / payload).read_bytes()).decode("ascii")
            body.append(f'<img alt="{e(heading)}" src="data:image/png;base64,{data}">')
        else:
            body.append(f"<p>{e(payload)}</p>")
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{e(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def _is_number(text) -> bool:
    try:
        float(text)
    except (TypeError, ValueError):
        return False
    return True
