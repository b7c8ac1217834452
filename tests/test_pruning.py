"""Merging same-action sibling leaves, and the pruning chosen on selection episodes."""

from types import SimpleNamespace

import jax
import numpy as np
import pytest
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

import gailjax as gj
from gailjax import cli, protocol, pruning, trees
from gailjax.errors import GailjaxError
from gailjax.trees.io import estimator_from_state, estimator_state


def _noisy(n=3000, seed=0):
    """One region (x0 > 0.3) mostly one class, label noise everywhere: a deep fit splits
    nodes into leaves of the same majority class (the impurity drops, the decision does not)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 4)).astype(np.float32)
    y = (x[:, 0] > 0.3).astype(np.int64)
    flip = rng.random(n) < 0.15
    y[flip] = rng.integers(0, 3, int(flip.sum()))
    probe = np.concatenate([x, 3 * rng.normal(size=(20_000, 4)).astype(np.float32)])
    return x, y, probe


def _raw_oblique(x, y):
    raw = trees.ObliqueTreeClassifier(max_depth=6, random_state=0)
    return raw.fit(x, y, projection=trees.oblique_directions(x, y))


@pytest.mark.parametrize(
    "make",
    [
        lambda x, y: DecisionTreeClassifier(max_depth=6, random_state=0).fit(x, y),
        _raw_oblique,
    ],
)
def test_merge_keeps_every_prediction_and_leaves_no_same_action_siblings(make):
    x, y, probe = _noisy()
    raw = make(x, y)
    assert pruning.same_action_siblings(raw) > 0  # the case under test is there
    merged = pruning.merge_same_leaves(raw)
    assert type(merged) is type(raw)
    assert pruning.same_action_siblings(merged) == 0
    assert merged.get_n_leaves() < raw.get_n_leaves()
    np.testing.assert_array_equal(merged.predict(probe), raw.predict(probe))
    np.testing.assert_array_equal(trees.predict(merged, probe), raw.predict(probe))
    # and the compiled walk agrees with scikit-learn's on the merged tree
    np.testing.assert_array_equal(trees.predict(merged, probe), merged.predict(probe))


def test_merge_of_a_regressor_with_equal_sibling_values():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 2)).astype(np.float32)
    raw = DecisionTreeRegressor(max_depth=3, random_state=0).fit(x, x[:, 0] + 0.5 * x[:, 1])
    data = estimator_state(raw)  # the tree file's estimator part (no compiled arrays)
    left, right = data["nodes"]["left_child"], data["nodes"]["right_child"]
    # every pair of sibling leaves gets one value: the whole tree decides one thing per pair
    for node in range(len(left)):
        a, b = left[node], right[node]
        if a != -1 and left[a] == -1 and left[b] == -1:
            data["values"][b] = list(data["values"][a])
    equal = estimator_from_state(data, ValueError)
    assert pruning.same_action_siblings(equal) > 0
    merged = pruning.merge_same_leaves(equal)
    assert pruning.same_action_siblings(merged) == 0
    probe = 3 * rng.normal(size=(5000, 2)).astype(np.float32)
    np.testing.assert_array_equal(merged.predict(probe), equal.predict(probe))
    assert merged.get_n_leaves() < equal.get_n_leaves()


def test_every_fit_is_merged():
    x, y, probe = _noisy()
    for split in ("axis", "oblique"):
        tree = trees.fit(x, y, max_depth=6, ccp_alpha=0.0, split=split)
        assert pruning.same_action_siblings(tree) == 0
    # a tree with nothing to merge is itself
    plain = DecisionTreeClassifier(max_depth=1).fit(x, x[:, 0] > 0)
    assert pruning.merge_same_leaves(plain) is plain


@pytest.mark.parametrize(
    "kind,split,weighted",
    [
        ("classifier", "axis", False),
        ("classifier", "oblique", True),
        ("regressor", "axis", True),
        ("regressor", "oblique", False),
        ("classifier", "oblique-node", True),  # its directions come from unpruned refits
        ("regressor", "oblique-node", False),
    ],
)
def test_pruning_a_fitted_tree_is_the_refit_with_that_alpha(kind, split, weighted):
    """The auto pruning prunes ONE fit by every alpha of its path (no refit per alpha): each
    pruned tree is, node for node, the tree ``trees.fit(..., ccp_alpha=alpha)`` fits."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(1500, 4)).astype(np.float32)
    if kind == "classifier":
        y = ((x[:, 0] + 0.5 * x[:, 1] + rng.normal(scale=0.6, size=1500)) > 0).astype(np.int64)
        y += x[:, 2] > 1
    else:
        y = np.sin(x[:, 0]) + 0.3 * x[:, 1] + rng.normal(scale=0.2, size=1500)
    weight = rng.uniform(0.1, 2.0, size=1500) if weighted else None
    fit = pruning.Fit(
        x, y, None, max_depth=5, random_state=3, sample_weight=weight, split=split, kind=kind
    )
    unmerged = fit.unmerged()
    alphas = pruning.pruning_path(unmerged)
    assert len(alphas) >= 4
    for alpha in alphas:
        pruned, refit = pruning.prune_fitted(unmerged, float(alpha)), fit.tree(float(alpha))
        assert trees.tree_to_json(pruned) == trees.tree_to_json(refit), alpha
    assert unmerged.get_n_leaves() > 1  # pruning worked on copies


def test_auto_pruning_is_chosen_on_its_own_episodes_deterministically():
    expert = gj.zoo_expert("CartPole-v1")
    settings = dict(depth=3, n_expert_episodes=2, pruning_episodes=4)
    a = gj.behavioural_cloning("CartPole-v1", expert, seed=3, **settings)
    b = gj.behavioural_cloning("CartPole-v1", expert, seed=3, **settings)
    assert a.config["ccp_alpha"] == "auto"
    rows = a.config["pruning_candidates"]
    assert len(rows) >= 2 and rows == b.config["pruning_candidates"]
    assert a.config["ccp_alpha_chosen"] == b.config["ccp_alpha_chosen"]
    assert trees.rules(a.tree) == trees.rules(b.tree)  # the same seed, the same tree
    # the best mean return, ties to fewer leaves
    best = max(rows, key=lambda r: (r["reward"], -r["n_leaves"]))
    assert a.config["ccp_alpha_chosen"] == best["ccp_alpha"]
    assert a.tree.get_n_leaves() == best["n_leaves"]
    # the chosen alpha refits the chosen tree
    again = trees.fit(
        a.expert_data.states,
        a.expert_data.actions,
        max_depth=3,
        ccp_alpha=a.config["ccp_alpha_chosen"],
        random_state=3,
    )
    assert trees.rules(again) == trees.rules(a.tree)
    # a fixed alpha is used as it is
    fixed = gj.behavioural_cloning("CartPole-v1", expert, seed=3, ccp_alpha=0.013, **settings)
    assert fixed.config["ccp_alpha_chosen"] == 0.013 and "pruning_candidates" not in fixed.config


def test_the_pruning_key_is_no_other_key_of_the_run():
    keys = protocol.algorithm_keys(0)
    mine = jax.random.key_data(pruning.pruning_key(keys.selection, 0))
    others = [jax.random.fold_in(keys.selection, i) for i in range(100)] + [
        keys.selection,
        protocol.evaluation_key(0),
        protocol.streams(0).test_set,
    ]
    assert not any(np.array_equal(mine, jax.random.key_data(k)) for k in others)
    assert pruning.PRUNING_TAG > 10**8  # above any round, epoch or episode index


@pytest.mark.parametrize("value", ["foo", "-1", "nan", "inf"])
def test_a_bad_ccp_alpha_flag_is_a_one_line_error(value, tmp_path, capsys):
    assert cli.main(["extract", "--ccp-alpha", value, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("gailjax extract: error: --ccp-alpha: expected")
    assert "'auto'" in err


def test_config_takes_auto_a_number_or_its_text():
    assert gj.BCConfig().ccp_alpha == "auto"
    assert gj.GAILConfig(ccp_alpha="0.013").ccp_alpha == 0.013
    assert gj.DAggerConfig(ccp_alpha=0).ccp_alpha == 0.0
    with pytest.raises(GailjaxError, match="ccp_alpha: expected 'auto' or a finite number"):
        gj.VIPERConfig(ccp_alpha="sometimes")
    with pytest.raises(GailjaxError, match="ccp_alpha: expected a finite value >= 0"):
        trees.fit(np.zeros((2, 1)), [0, 1], max_depth=1, ccp_alpha="auto")


def test_the_paper_preset_keeps_the_papers_pruning(monkeypatch):
    from gailjax.sweep import tasks
    from gailjax.sweep.config import PRESETS, preset

    grid_runs, settings = preset("paper")
    assert settings["gail"]["ccp_alpha"] == 0.013 == gj.trees.PAPER_CCP_ALPHA
    assert "0.013" in PRESETS["paper"]
    # and the grid's pruning reaches every algorithm of the sweep, not GAIL's alone
    seen = []
    real = tasks.algorithm

    def record(env, expert, config, seed):  # every non-GAIL run, with its built config
        seen.append(config.ccp_alpha)

    monkeypatch.setattr(
        tasks, "algorithm", lambda name: SimpleNamespace(config=real(name).config, run=record)
    )
    for task in tasks.plan([s for s in grid_runs if s.algorithm != "gail"], **settings["gail"]):
        tasks.extract_task(task, None)
    assert len(seen) == len([s for s in grid_runs if s.algorithm != "gail"])
    assert set(seen) == {0.013}
