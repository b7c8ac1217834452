"""gailjax.trees.text: the rules read with names."""

import numpy as np
import pytest
from test_trees import _expert_data

from gailjax import envs, trees


def test_rules_use_feature_and_action_names():
    spec = envs.make("CartPole-v1")
    X, y = _expert_data("CartPole-v1", 3)
    tree = trees.fit(X, y, max_depth=2, ccp_alpha=0.0)
    text = trees.rules(tree, spec.feature_names, spec.action_names)
    t = tree.tree_
    assert text.startswith(f"if {spec.feature_names[t.feature[0]]} <= ")
    assert f"{np.float32(t.threshold[0]):.4g}"[:4] in text.splitlines()[0]
    assert "push left (action 0)" in text or "push right (action 1)" in text
    assert text.count("if ") == tree.tree_.node_count - tree.get_n_leaves()
    with pytest.raises(ValueError, match="feature_names"):
        trees.rules(tree, ["only", "two"], spec.action_names)


# --- bad input ------------------------------------------------------------------------------------
