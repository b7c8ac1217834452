"""gailjax.trees.io: ONE tree file format (gailjax.tree/2), one writer, one reader; the two
formats before it (tests/data/trees, written by the code before) still read, bit for bit."""

import json
from pathlib import Path

import numpy as np
import pytest

from gailjax import export, trees
from gailjax.errors import GailjaxError

DATA = Path(__file__).parent / "data" / "trees"
EXPECTED = json.loads((DATA / "expected.json").read_text())
STATES = np.asarray(EXPECTED["states"], np.float32)


def _same_arrays(a: trees.TreeArrays, b: trees.TreeArrays) -> None:
    for field in ("feature", "is_split", "leaf_action", "proj_feature", "proj_weight"):
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None), field
        if x is not None:
            assert np.asarray(x).dtype == np.asarray(y).dtype, field
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(
        np.asarray(a.threshold).view(np.uint32), np.asarray(b.threshold).view(np.uint32)
    )
    assert a.n_features == b.n_features and a.max_depth == b.max_depth


@pytest.mark.parametrize("name", ["v1_classifier", "v1_oblique", "v1_regressor"])
def test_an_old_tree_json_reads_and_writes_again_bit_for_bit(name):
    data = json.loads((DATA / f"{name}.json").read_text())
    assert data["format"] == trees.OLD_TREE_FORMAT
    file = trees.read(data, name)
    np.testing.assert_array_equal(trees.predict(file.estimator, STATES), EXPECTED[name])
    np.testing.assert_array_equal(trees.predict(file.arrays, STATES), EXPECTED[name])
    again = trees.read(json.loads(json.dumps(trees.tree_to_json(file.estimator))))
    assert again.format == trees.TREE_FORMAT
    _same_arrays(again.arrays, file.arrays)
    _same_arrays(trees.compile_tree(again.estimator), file.arrays)
    assert trees.rules(again.estimator) == trees.rules(file.estimator)


def test_an_old_export_json_reads_as_its_tree_json_compiled():
    data = json.loads((DATA / "export_v1.json").read_text())
    assert data["format"] == trees.OLD_EXPORT_FORMAT
    file = trees.read(data, "export_v1.json")
    assert file.estimator is None and file.env == "CartPole-v1"
    assert file.action_names == ["push left", "push right"]
    old_tree = trees.tree_from_json(json.loads((DATA / "v1_classifier.json").read_text()))
    _same_arrays(file.arrays, trees.compile_tree(old_tree))
    np.testing.assert_array_equal(trees.predict(file.arrays, STATES), EXPECTED["export_v1"])
    np.testing.assert_array_equal(
        trees.predict(export.tree_arrays_from_json(data), STATES), EXPECTED["export_v1"]
    )
    with pytest.raises(GailjaxError, match="export_v1.json: .* compiled arrays alone"):
        trees.tree_from_json(data, "export_v1.json")


def test_tree_json_and_export_json_are_one_format():
    old_tree = trees.tree_from_json(json.loads((DATA / "v1_classifier.json").read_text()))
    names = ["cart position", "cart velocity", "pole angle", "pole angular velocity"]
    tree_json = trees.tree_to_json(old_tree)
    exported = export.to_json(old_tree, names, ["push left", "push right"], env_name="CartPole-v1")
    assert tree_json["format"] == exported["format"] == trees.TREE_FORMAT
    assert set(exported) == set(tree_json)  # the same fields; the export's carry the names
    for field in ("kind", "params", "classes", "nodes", "values", "arrays"):
        assert exported[field] == tree_json[field]
    assert tree_json["env"] is tree_json["feature_names"] is None
    assert exported["tree"]["feature_name"] == names[exported["tree"]["feature"]]
    back = trees.read(json.loads(json.dumps(exported)))
    assert back.env == "CartPole-v1" and back.feature_names == names
    _same_arrays(back.arrays, trees.compile_tree(old_tree))


def _next_float32(t: float) -> float:
    return float(np.nextafter(np.float32(t), np.float32(np.inf)))


def test_arrays_that_are_not_the_nodes_compiled_form_are_refused():
    data = json.loads((DATA / "v1_oblique.json").read_text())
    tree = trees.tree_from_json(data)
    fresh = json.loads(json.dumps(trees.tree_to_json(tree)))
    assert "proj_weight" in fresh["arrays"]
    for field, change in (
        ("threshold", lambda a: a["threshold"].__setitem__(0, _next_float32(a["threshold"][0]))),
        ("leaf_action", lambda a: a.__setitem__("leaf_action", [1 - x for x in a["leaf_action"]])),
        ("proj_weight", lambda a: a["proj_weight"][-1].__setitem__(0, 0.5)),
    ):
        broken = json.loads(json.dumps(fresh))
        change(broken["arrays"])
        with pytest.raises(
            GailjaxError, match=rf"^x.json: not a gailjax tree file .arrays.{field}"
        ):
            trees.read(broken, "x.json")
    broken = json.loads(json.dumps(fresh))
    broken["arrays"]["is_split"][1:3] = [True, True]  # real splits below...
    broken["arrays"]["is_split"][0] = False  # ...a filler
    broken["arrays"]["threshold"][0:3] = [None, 0.0, 0.0]
    with pytest.raises(GailjaxError, match="a real split below a filler"):
        trees.read(broken, "x.json")
    for damage in ({"format": "gailjax.tree/9"}, {"arrays": [1, 2]}):
        with pytest.raises(GailjaxError, match="^x.json: not a gailjax tree file"):
            trees.read({**fresh, **damage}, "x.json")


def test_a_regression_tree_file_holds_float32_leaf_values_exactly():
    data = json.loads((DATA / "v1_regressor.json").read_text())
    tree = trees.tree_from_json(data)
    fresh = json.loads(json.dumps(trees.tree_to_json(tree)))
    assert np.asarray(fresh["arrays"]["leaf_action"]).shape[1] == 2
    assert set(fresh["tree"]["left"]["left"]) == {"action"}  # a leaf: its values
    _same_arrays(trees.read(fresh).arrays, trees.compile_tree(tree))
    fresh["arrays"]["leaf_action"][0][0] = 0.1  # not a float32 value
    with pytest.raises(GailjaxError, match="leaf_action: expected finite float32 values"):
        trees.read(fresh, "x.json")


def test_compiled_arrays_alone_write_and_read_back():
    tree = trees.tree_from_json(json.loads((DATA / "v1_classifier.json").read_text()))
    arrays = trees.compile_tree(tree)
    data = json.loads(json.dumps(trees.to_json(arrays)))
    assert "nodes" not in data and data["format"] == trees.TREE_FORMAT
    file = trees.read(data)
    assert file.estimator is None
    _same_arrays(file.arrays, arrays)
