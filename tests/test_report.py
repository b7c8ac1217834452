"""The insight report: files, numbers, leaf statistics, trajectory similarity, the CLI."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from matplotlib import image as mpimg

import gailjax as gj
from gailjax import cli, metrics, protocol, trees
from gailjax.report import leaf_statistics, plots, write_report, write_report_for_tree
from gailjax.rollout import rollout

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
N_EPISODES = 5


@pytest.fixture(scope="module", params=["MountainCar-v0", "CartPole-v1"])
def report_dir(request, tmp_path_factory):
    name = request.param
    env, expert = gj.make(name), gj.zoo_expert(name)
    extraction = gj.behavioural_cloning(env, expert, depth=2, n_expert_episodes=2, seed=7)
    out = tmp_path_factory.mktemp(name)
    page = write_report(extraction, env, expert, out, n_episodes=N_EPISODES)
    return out, page, env, expert, extraction


def _table_rows(markdown: str, heading: str) -> list[list[str]]:
    section = markdown.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    rows = [line.strip("|").split(" | ") for line in section.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in row] for row in rows[2:]]  # skip header and rule


def test_files_are_valid_png_and_html(report_dir):
    out, page, env, _, _ = report_dir
    assert page == out / "report.html"
    for name in ("rules.md", "report.md", "metrics.json", "report.html"):
        assert (out / name).stat().st_size > 0
    for name in ("tree.png", "state_action.png", "trajectories.png"):
        data = (out / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE
        pixels = mpimg.imread(out / name)
        assert pixels.ndim == 3 and pixels.shape[0] > 200 and pixels.shape[1] > 400
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") and "<html" in text and "</html>" in text
    assert text.count("data:image/png;base64,") == 3
    assert 'src="tree.png"' not in text  # self-contained
    numbers = json.loads((out / "metrics.json").read_text())
    for value in (numbers["fidelity_expert_states"], numbers["trajectory_similarity"]):
        assert f"{value:.6g}" in text
    assert env.feature_names[0] in text


def test_every_number_in_report_md_is_in_metrics_json(report_dir):
    out, _, env, _, extraction = report_dir
    numbers = json.loads((out / "metrics.json").read_text())
    assert set(numbers) >= {
        "reward",
        "fidelity_expert_states",
        "fidelity_own_states",
        "trajectory_similarity",
        "n_leaves",
    }
    assert set(numbers["reward"]) == {"mean", "std", "min", "max", "n_episodes"}
    assert numbers["n_leaves"] == extraction.arrays.n_leaves
    md = (out / "report.md").read_text()
    shown = dict(_table_rows(md, "Results"))
    expected = {
        "evaluation episodes (expert and tree each)": N_EPISODES,
        "expert test set: episodes": N_EPISODES,
        "fidelity on expert states (fraction)": numbers["fidelity_expert_states"],
        "fidelity on the tree's own states (fraction)": numbers["fidelity_own_states"],
        "trajectory similarity: mean Wasserstein-1 distance": numbers["trajectory_similarity"],
        "number of leaves": numbers["n_leaves"],
        "expert test-set states (valid steps)": numbers["n_expert_states"],
        **{f"tree reward {k}": numbers["reward"][k] for k in ("mean", "std", "min", "max")},
        **{
            f"expert reward {k}": numbers["expert_reward"][k] for k in ("mean", "std", "min", "max")
        },
        **{
            f"Wasserstein-1 distance, {name}": w
            for name, w in zip(
                env.feature_names, numbers["trajectory_similarity_per_feature"], strict=True
            )
        },
    }
    assert set(shown) == set(expected)
    for label, value in expected.items():
        assert float(shown[label]) == value, label
    for row, stats in zip(
        _table_rows(md, "Leaves on the expert's states"), numbers["leaves"], strict=True
    ):
        assert int(row[0]) == stats["leaf"] and int(row[3]) == stats["n_states"]
        # shares as a person reads them (one decimal of a percent); exact in metrics.json
        assert row[4] == f"{100 * stats['share']:.1f}%"
        assert (
            row[5] == "n/a"
            if stats["agreement"] is None
            else row[5] == f"{100 * stats['agreement']:.1f}%"
        )
    # the rules' thresholds are the tree's, the config is shown as given
    assert trees.rules(extraction.arrays, env.feature_names, env.action_names).splitlines()[0] in md
    assert "| depth | 2 |" in md and f"| environment | {env.name} |" in md


def test_report_numbers_follow_the_evaluation_protocol(report_dir):
    out, _, env, expert, extraction = report_dir
    numbers = json.loads((out / "metrics.json").read_text())
    # recomputed by hand from the protocol's streams of the extraction's seed (7)
    test_set = rollout(env, expert, protocol.streams(7).test_set, N_EPISODES)
    key = protocol.evaluation_key(7)
    expert_traj = rollout(env, expert, key, N_EPISODES)
    tree_traj = rollout(env, extraction.policy, key, N_EPISODES)
    similarity = metrics.trajectory_similarity(expert_traj, tree_traj)
    fid_test = metrics.fidelity_on_trajectories(extraction.policy, test_set)
    fid_own = metrics.fidelity_on_trajectories(extraction.policy, tree_traj, labeller=expert)
    assert numbers["reward"]["mean"] == pytest.approx(float(tree_traj.returns.mean()), rel=1e-5)
    assert numbers["expert_reward"]["mean"] == pytest.approx(
        float(expert_traj.returns.mean()), rel=1e-5
    )
    assert numbers["fidelity_expert_states"] == pytest.approx(fid_test, rel=1e-5)
    assert numbers["fidelity_own_states"] == pytest.approx(fid_own, rel=1e-5)
    assert numbers["trajectory_similarity"] == pytest.approx(similarity["mean"], rel=1e-5)
    # leaf statistics cover every valid test-set state once, and their agreement is the fidelity
    assert sum(s["n_states"] for s in numbers["leaves"]) == test_set.n_steps
    assert numbers["n_expert_states"] == test_set.n_steps == numbers["n_test_pairs"]
    agree = sum(s["agreement"] * s["n_states"] for s in numbers["leaves"] if s["n_states"])
    assert agree / test_set.n_steps == pytest.approx(fid_test, abs=1e-4)


def test_leaf_index_matches_predict_and_counts_sum():
    # a depth-2 tree fitted on Acrobot's expert states (6 features), without an extraction's
    # evaluation (its many Acrobot episodes cost ~30 s and are not what this test checks)
    env, expert = gj.make("Acrobot-v1"), gj.zoo_expert("Acrobot-v1")
    traj = rollout(env, expert, 3, 4)
    mask = np.asarray(traj.mask)
    states = np.asarray(traj.obs)[mask]
    tree = trees.fit(states, np.asarray(traj.actions)[mask], max_depth=2, ccp_alpha=0.0)
    arrays = trees.compile_tree(tree)
    assert arrays.n_leaves > 2  # a tree with leaves to count
    heap = trees.leaf_indices(arrays, states)
    np.testing.assert_array_equal(
        np.asarray(arrays.leaf_action)[heap], trees.predict(arrays, states)
    )
    leaf_list = trees.leaves(arrays, env.feature_names)
    assert len(leaf_list) == arrays.n_leaves
    stats = leaf_statistics(arrays, leaf_list, states, np.asarray(traj.actions)[mask])
    assert sum(s["n_states"] for s in stats) == int(mask.sum())
    assert set(heap) <= {leaf.heap_leaf for leaf in leaf_list}


def test_leaf_index_of_a_shallow_leaf_is_unique():
    # depth-1 scikit-learn tree compiled for depth 3: filler splits must not scatter the leaf
    states = np.array([[0.0, 0.0], [1.0, 5.0], [2.0, -5.0], [3.0, 1.0]], np.float32)
    tree = trees.fit(states, [0, 0, 1, 1], max_depth=1, ccp_alpha=0.0)
    arrays = trees.compile_tree(tree, max_depth=3)
    leaf_list = trees.leaves(arrays, ["a", "b"])
    assert [leaf.conditions for leaf in leaf_list] == [("a <= 1.5",), ("a > 1.5",)]
    stats = leaf_statistics(arrays, leaf_list, states, [0, 1, 1, 1])
    assert [s["n_states"] for s in stats] == [2, 2]
    assert [s["agreement"] for s in stats] == [0.5, 1.0]


def test_trajectory_similarity_zero_then_growing_with_shift():
    env, expert = gj.make("CartPole-v1"), gj.zoo_expert("CartPole-v1")
    traj = rollout(env, expert, 0, 3)
    same = metrics.trajectory_similarity(traj, traj)
    assert same["mean"] == 0.0 and same["per_feature"] == [0.0] * env.obs_dim
    small = metrics.trajectory_similarity(traj, traj._replace(obs=traj.obs + 0.1))
    large = metrics.trajectory_similarity(traj, traj._replace(obs=traj.obs + 0.5))
    assert 0.0 < small["mean"] < large["mean"]
    assert small["mean"] == pytest.approx(0.1, rel=1e-4)
    assert large["per_feature"] == pytest.approx([0.5] * env.obs_dim, rel=1e-4)
    # padded steps (mask False) do not count
    garbage = traj._replace(obs=np.where(np.asarray(traj.mask)[..., None], traj.obs, 1e3))
    assert metrics.trajectory_similarity(traj, garbage)["mean"] == 0.0
    with pytest.raises(ValueError, match="no valid step"):
        metrics.trajectory_similarity(traj, traj._replace(mask=np.zeros_like(traj.mask)))


def test_cli_extract_report_and_report(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--env", "CartPole-v1", "--depth", "2"]
    argv += ["--n-expert-episodes", "2"]
    assert cli.main([*argv, "--n-eval-episodes", "3", "--out", str(out), "--report"]) == 0
    printed = capsys.readouterr().out
    assert "trajectory similarity" in printed
    results = json.loads((out / "results.json").read_text())
    similarity = results["metrics"]["trajectory_similarity"]
    assert similarity > 0 and f"{similarity:.4g}" in printed
    first = json.loads((out / "report" / "metrics.json").read_text())
    assert first["trajectory_similarity"] == pytest.approx(similarity, rel=1e-5)
    assert first["reward"]["mean"] == pytest.approx(results["metrics"]["reward"]["mean"], rel=1e-5)
    assert first["fidelity_expert_states"] == pytest.approx(
        results["metrics"]["fidelity_expert_states"], rel=1e-5
    )
    (out / "report" / "metrics.json").unlink()
    assert cli.main(["report", str(out)]) == 0
    again = json.loads((out / "report" / "metrics.json").read_text())
    assert again == first  # both paths share one report writer and one evaluation
    assert (out / "report" / "report.html").read_text().count("data:image/png;base64,") == 3


def test_cli_report_errors(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "results.json not found" in capsys.readouterr().err


def test_report_help():
    def help_of(*argv):
        run = subprocess.run(
            [sys.executable, "-m", "gailjax", *argv, "--help"], capture_output=True, text=True
        )
        assert run.returncode == 0, run.stderr
        return run.stdout

    text = help_of("report")
    for flag in ("RESULTS_DIR", "--out", "--n-episodes", "--seed", "report.html"):
        assert flag in text
    assert "--report" in help_of("extract")


def test_rules_md_has_leaf_statistics(report_dir):
    out, _, env, _, extraction = report_dir
    rules_md = (out / "rules.md").read_text()
    assert "# leaf 1" in rules_md and "## In words" in rules_md
    numbers = json.loads((out / "metrics.json").read_text())
    for stats in numbers["leaves"]:
        assert re.search(rf"Leaf {stats['leaf']}: when .*\*\*", rules_md)
    for name in env.action_names:
        if name in trees.rules(extraction.arrays, env.feature_names, env.action_names):
            assert name in rules_md


def test_an_oblique_regression_tree_is_drawn_on_its_named_sums(tmp_path):
    # `extract --env Pendulum-v1 --split oblique --report` drew the tree with the 3 raw names
    # for its 6 projected features: IndexError inside plot_tree
    env = gj.make("Pendulum-v1")
    X = np.random.default_rng(0).uniform(-1, 1, size=(300, 3)).astype(np.float32)
    tree = trees.fit(X, X[:, :1] + X[:, 1:2], max_depth=2, kind="regressor", split="oblique")
    drawn, names = trees.drawable(tree, env.feature_names)
    assert drawn.n_features_in_ == len(names) == tree.tree_.n_features == 6
    assert names[3] == "0.71 cos(angle) + 0.71 sin(angle)" and 3 in set(tree.tree_.feature)
    np.testing.assert_array_equal(drawn.tree_.value, tree.tree_.value)
    path = plots.plot_tree_diagram(tree, env, "oblique", tmp_path / "tree.png")
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    # an oblique classifier goes the same way (it was drawn right, by code of its own)
    labels = (X[:, 0] + X[:, 1] > 0).astype(int)
    cartpole = gj.make("CartPole-v1")
    classifier = trees.fit(np.hstack([X, -X[:, :1]]), labels, max_depth=2, split="oblique")
    assert trees.drawable(classifier, cartpole.feature_names)[0].n_features_in_ == 4 + 6
    path = plots.plot_tree_diagram(classifier, cartpole, "oblique", tmp_path / "classes.png")
    assert path.read_bytes()[:8] == PNG_SIGNATURE


def test_report_md_keeps_hostile_config_text_inside_its_cells(report_dir, tmp_path):
    # report.html escaped these; report.md let a newline end its table and raw HTML through
    _, _, env, expert, extraction = report_dir
    evaluated = protocol.evaluate_tree(env, expert, extraction, seed=7, n_episodes=N_EPISODES)
    hostile = {
        "note": "a\n## Injected heading\n| forged | row |",
        "spec": "<script>alert(1)</script>",
        "picture": '<img src=x onerror="alert(1)">',
        "link": "[click](javascript:alert(1))",
        "entity": "&lt;b&gt;",
        "pipe": "a|b",
    }
    out = tmp_path / "report"
    write_report_for_tree(
        extraction.tree, env, expert, {**extraction.config, **hostile}, out, evaluated,
        algorithm="bc\n# <script>x</script>",
    )  # fmt: skip
    for name in ("report.md", "rules.md"):
        text = (out / name).read_text()
        assert not re.search(r"<\s*(script|img)", text, re.IGNORECASE), name
        assert not re.search(r"(?<!\\)\]\(javascript:", text), name  # a link, not its text
        assert "&lt;b&gt;" not in text, name  # an entity's text, not the entity
        assert "\n# <" not in text and "\n## Injected" not in text, name
    md = (out / "report.md").read_text()
    config = md.split("## Configuration\n\n", 1)[1].split("\n\n", 1)[0].splitlines()
    settings = {"environment", "algorithm", "expert", *extraction.config, *hostile}
    assert len(config) == 2 + len(settings) and all(line.startswith("|") for line in config)
    assert "| pipe | a\\|b |" in config and "| depth | 2 |" in config
    assert "| environment | " + env.name + " |" in config  # plain text stays as it was


def test_a_deep_tree_is_drawn_as_its_top_levels(tmp_path):
    """Issue 34 item 9: a depth-15 tree's drawing took a minute, then was "too large"; a tree
    of more leaves than a row holds is drawn as its top levels, and its title says so."""
    from gailjax.report import plots

    rng = np.random.default_rng(0)
    states = rng.normal(size=(4000, 4)).astype(np.float32)
    deep = trees.fit(states, rng.integers(0, 2, 4000), max_depth=15, ccp_alpha=0.0)
    assert deep.get_depth() == 15 and deep.get_n_leaves() > 10 * plots.MAX_DRAWN_LEAVES
    cut = plots.drawn_levels(deep)
    assert cut is not None and 1 <= cut < 15
    path = plots.plot_tree_diagram(deep, gj.make("CartPole-v1"), "deep", tmp_path / "tree.png")
    width = mpimg.imread(path).shape[1]
    assert width <= plots.MAX_DRAWN_LEAVES * 3.2 * plots.DPI * 1.1  # a row of at most that many
    small = trees.fit(states, (states[:, 0] > 0).astype(int), max_depth=2)
    assert plots.drawn_levels(small) is None  # a readable tree is drawn whole, as before


def test_the_report_leads_with_the_headline_numbers(report_dir):
    out, page, _, _, extraction = report_dir
    numbers = json.loads((out / "metrics.json").read_text())
    md = (out / "report.md").read_text()
    headings = re.findall(r"^## (.+)$", md, flags=re.M)
    assert headings[0] == "At a glance"
    assert headings.index("Results") > headings.index("Tree")  # the exact numbers come later
    glance = md.split("## At a glance\n", 1)[1].split("\n## ", 1)[0]
    assert f"{100 * numbers['fidelity_expert_states']:.1f}% of the expert's states" in glance
    assert f"{100 * numbers['fidelity_own_states']:.1f}% of its own" in glance
    assert f"{numbers['reward']['mean']:.1f} ± {numbers['reward']['std']:.1f}" in glance
    assert f"{extraction.arrays.n_leaves} leaves, depth <= 2" in glance
    assert page.read_text().count('<div class="card">') == 4


def test_a_result_writes_the_report_its_parts_write(tmp_path):
    result = gj.extract("CartPole-v1", "controller", gj.BCConfig(depth=2), n_eval_episodes=5)
    ex = result.extraction
    write_report(ex, result.env, result.expert, tmp_path / "parts", evaluated=result.evaluated)
    write_report(result, tmp_path / "result")
    write_report_for_tree(result, tmp_path / "for_tree")
    for name in ("metrics.json", "rules.md", "report.md"):
        expected = (tmp_path / "parts" / name).read_text()
        assert (tmp_path / "result" / name).read_text() == expected
        assert (tmp_path / "for_tree" / name).read_text() == expected
