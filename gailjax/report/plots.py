"""The report's figures: the tree, states coloured by action, and expert vs tree trajectories.

Figures are drawn on matplotlib's Agg canvas, so they render without a display.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import matplotlib

from gailjax.errors import GailjaxError

matplotlib.use("Agg")  # headless: the report is written to files, never shown

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, to_rgb  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from sklearn.tree import DecisionTreeClassifier, plot_tree  # noqa: E402

from gailjax import trees  # noqa: E402
from gailjax.envs import EnvSpec  # noqa: E402
from gailjax.rollout import Trajectories  # noqa: E402
from gailjax.trees import TreeArrays  # noqa: E402

DPI = 110
EPISODE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def action_colours(n_actions: int) -> list:
    # Set2 is readable for colour-blind readers and stays distinct from the black markers.
    palette = plt.get_cmap("Set2" if n_actions <= 8 else "tab20").colors
    return [palette[a % len(palette)] for a in range(n_actions)]


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


# the most boxes a row of the tree figure holds (a depth-5 tree's leaves): a larger tree is
# drawn as its top levels (the rest "(...)"), so the figure stays readable and quick to draw
MAX_DRAWN_LEAVES = 32


def drawn_levels(tree) -> int | None:
    """How many levels of ``tree`` the figure draws: ``None`` for all of them, else the most
    whose bottom row (leaves above it, and the "(...)" under each split cut off) holds at most
    :data:`MAX_DRAWN_LEAVES` boxes."""
    t = tree.tree_
    if t.n_leaves <= MAX_DRAWN_LEAVES:
        return None
    left, right = t.children_left, t.children_right
    level, leaves_above, levels = np.array([0]), 0, 0
    while True:  # levels + 1 levels drawn: boxes = leaves above + leaves here + 2 per split here
        is_split = left[level] != -1
        splits = level[is_split]
        boxes = leaves_above + int((~is_split).sum()) + 2 * splits.size
        if boxes > MAX_DRAWN_LEAVES:
            return max(levels - 1, 0)
        leaves_above += int((~is_split).sum())
        level = np.concatenate([left[splits], right[splits]])
        levels += 1


def plot_tree_diagram(tree: DecisionTreeClassifier, env: EnvSpec, title: str, path: Path) -> Path:
    """The tree as boxes: each split's condition, samples, and the class (action) it predicts
    (a regression tree: the action value it predicts). A tree of more than
    :data:`MAX_DRAWN_LEAVES` leaves is drawn as its top levels (:func:`drawn_levels`), and the
    title says so; its every rule is in rules.md."""
    cut = drawn_levels(tree)
    if cut is None:
        width, depth = tree.get_n_leaves(), max(tree.get_depth(), 1)
    else:
        width, depth = MAX_DRAWN_LEAVES, cut + 1  # the "(...)" row below the last level
        title = (
            f"{title}: its top {cut + 1} levels (of {tree.get_depth() + 1}; the whole tree "
            "is in rules.md)"
        )
    # a box is as wide as its value list: one share per action (a classifier's), so a leaf's
    # room grows with the actions, and neighbouring leaves' boxes do not overlap
    classifier = isinstance(tree, DecisionTreeClassifier)  # else a regressor: value = action
    values = len(tree.classes_) if classifier else 1
    per_leaf = 2.0 + 0.7 * max(values, 2)
    fig, ax = plt.subplots(figsize=(max(7.0, per_leaf * width), 1.9 * (depth + 1) + 0.8))
    class_names = [env.action_names[int(c)] for c in tree.classes_] if classifier else None
    drawn, names = trees.drawable(tree, env.feature_names)  # oblique: the sums, named
    plot_tree(
        drawn,
        max_depth=cut,
        feature_names=names,
        class_names=class_names,
        filled=True,
        rounded=True,
        impurity=False,
        proportion=True,
        precision=4,
        fontsize=11,
        ax=ax,
    )
    if not classifier:
        ax.set_title(
            f"{title}\nsamples: share of the training pairs reaching a node; value: its "
            f"{', '.join(env.action_names)}; left branch: condition True",
            fontsize=12,
        )
        return _save(fig, path)
    tree = drawn
    _recolour_boxes(ax, class_names, [action_colours(env.n_actions)[int(c)] for c in tree.classes_])
    ax.set_title(
        f"{title}\nsamples: share of the training pairs reaching a node; value: their share of "
        f"each action [{', '.join(class_names)}]; left branch: condition True",
        fontsize=12,
    )
    return _save(fig, path)


def _recolour_boxes(ax, class_names, colours) -> None:
    """Give each node box its action's colour (the one every other figure uses), paler where the
    node is mixed, as ``plot_tree(filled=True)`` does with its own palette."""
    for text in ax.texts:
        body = text.get_text()
        patch = text.get_bbox_patch()
        match = re.search(r"class = (.+)$", body, flags=re.MULTILINE)
        shares = re.search(r"value = \[([^\]]+)\]", body)
        if patch is None or match is None or match.group(1) not in class_names:
            continue
        colour = np.asarray(to_rgb(colours[class_names.index(match.group(1))]))
        purity = 1.0
        if shares is not None and len(class_names) > 1:
            top = max(float(v) for v in shares.group(1).split(","))
            purity = (top - 1 / len(class_names)) / (1 - 1 / len(class_names))
        patch.set_facecolor(1 - (0.25 + 0.75 * purity) * (1 - colour))


def feature_pair(arrays: TreeArrays, n_features: int) -> tuple[int, int]:
    """The two features the tree splits on most (ties: the earlier feature); a tree using one
    feature is paired with the lowest other feature."""
    if n_features < 2:
        raise GailjaxError("state-action plots need at least two features")
    used = np.asarray(arrays.feature)[np.asarray(arrays.is_split)]
    counts = np.bincount(used, minlength=n_features) if used.size else np.zeros(n_features, int)
    # ties: the feature split on nearer the root (heap order is breadth first) comes first
    split_features = np.where(np.asarray(arrays.is_split), np.asarray(arrays.feature), -1)
    first_use = [
        int(np.argmax(split_features == j)) if (split_features == j).any() else len(used) + j
        for j in range(n_features)
    ]
    order = sorted(range(n_features), key=lambda j: (-counts[j], first_use[j], j))
    first, second = order[0], order[1]
    return tuple(sorted((first, second)))


def _observation_box(env: EnvSpec, states: np.ndarray, i: int, j: int):
    """The observation space's bounds on features i, j; the data range where they are
    unbounded (or absurdly wide)."""
    low = high = None
    try:
        space = env.env.observation_space(env.params)
        low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    except (AttributeError, NotImplementedError, TypeError):
        pass
    box = []
    for f in (i, j):
        lo, hi = float(states[:, f].min()), float(states[:, f].max())
        pad = 0.05 * (hi - lo or 1.0)
        if low is not None and np.isfinite(low[f]) and np.isfinite(high[f]) and high[f] < 1e6:
            box.append((float(low[f]), float(high[f])))
        else:
            box.append((lo - pad, hi + pad))
    return box


def plot_state_action(
    arrays: TreeArrays, env: EnvSpec, expert_traj: Trajectories, path: Path
) -> Path:
    """Expert-visited states coloured by the expert's and by the tree's action, disagreements
    as black crosses; for 2-D observations also the tree's decision regions over the whole
    observation box with expert trajectories on top. Long because the panels share one
    figure's axes, colours and limits, drawn in order."""
    mask = np.asarray(expert_traj.mask)
    states = np.asarray(expert_traj.obs, np.float32)[mask]
    expert_actions = np.asarray(expert_traj.actions)[mask]
    tree_actions = trees.predict(arrays, states)
    disagree = tree_actions != expert_actions
    i, j = feature_pair(arrays, env.obs_dim)
    colours = action_colours(env.n_actions)
    regions = env.obs_dim == 2
    n_panels = 3 if regions else 2
    fig, axes = plt.subplots(1, n_panels, figsize=(6.2 * n_panels, 5.4), squeeze=False)
    axes = axes[0]
    point_colours = np.asarray(colours)

    axes[0].scatter(
        states[:, i], states[:, j], c=point_colours[expert_actions], s=4, rasterized=True
    )
    axes[0].set_title("expert's action on its own states")
    axes[1].scatter(states[:, i], states[:, j], c=point_colours[tree_actions], s=4, rasterized=True)
    axes[1].scatter(
        states[disagree, i],
        states[disagree, j],
        marker="x",
        c="black",
        s=10,
        linewidths=0.7,
        alpha=0.6,
        rasterized=True,
    )
    axes[1].set_title(
        f"tree's action on the expert's states\n"
        f"({int(disagree.sum())} of {len(states)} states disagree)"
    )
    action_handles = [
        Patch(color=colours[a], label=f"{name} (action {a})")
        for a, name in enumerate(env.action_names)
    ]
    cross = Line2D(
        [], [], marker="x", color="black", linestyle="none", label="tree disagrees with expert"
    )
    axes[0].legend(handles=action_handles, loc="best", fontsize=9, title="expert's action")
    axes[1].legend(handles=[*action_handles, cross], loc="best", fontsize=9, title="tree's action")

    if regions:
        (x_lo, x_hi), (y_lo, y_hi) = _observation_box(env, states, i, j)
        gx, gy = np.meshgrid(np.linspace(x_lo, x_hi, 400), np.linspace(y_lo, y_hi, 300))
        grid = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)
        predicted = trees.predict(arrays, grid).reshape(gx.shape)
        ax = axes[2]
        ax.pcolormesh(
            gx,
            gy,
            predicted,
            cmap=ListedColormap(colours),
            vmin=-0.5,
            vmax=env.n_actions - 0.5,
            shading="auto",
            alpha=0.55,
            rasterized=True,
        )
        obs = np.asarray(expert_traj.obs)
        for e in range(obs.shape[0]):
            valid = mask[e]
            ax.plot(obs[e, valid, i], obs[e, valid, j], color="black", lw=0.5, alpha=0.35)
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_title("tree's decision regions over the observation box\nexpert trajectories on top")
        trajectory = Line2D([], [], color="black", lw=1, label="expert trajectory")
        ax.legend(handles=[*action_handles, trajectory], loc="best", fontsize=9)

    for ax in axes:
        ax.set_xlabel(env.feature_names[i])
        ax.set_ylabel(env.feature_names[j])
        ax.grid(alpha=0.25)
    fig.suptitle(f"{env.name}: states visited by the expert ({expert_traj.obs.shape[0]} episodes)")
    fig.tight_layout()
    return _save(fig, path)


def plot_trajectories(
    env: EnvSpec,
    expert_traj: Trajectories,
    tree_traj: Trajectories,
    per_feature_distance: Sequence[float],
    path: Path,
    *,
    n_shown: int = 3,
) -> Path:
    """Expert and tree episodes from the same start states, feature by feature over time, and
    the per-feature Wasserstein distances between their visited states."""
    n_shown = min(n_shown, expert_traj.obs.shape[0], len(EPISODE_COLOURS))
    n_panels = env.obs_dim + 1
    n_cols = 2
    n_rows = -(-n_panels // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(13, 3.3 * n_rows), squeeze=False)
    flat = axes.ravel()
    expert_obs, tree_obs = np.asarray(expert_traj.obs), np.asarray(tree_traj.obs)
    expert_mask, tree_mask = np.asarray(expert_traj.mask), np.asarray(tree_traj.mask)
    for f, name in enumerate(env.feature_names):
        ax = flat[f]
        for e in range(n_shown):
            colour = EPISODE_COLOURS[e]
            t_expert = np.flatnonzero(expert_mask[e])
            t_tree = np.flatnonzero(tree_mask[e])
            ax.plot(t_expert, expert_obs[e, t_expert, f], color=colour, lw=1.4)
            ax.plot(t_tree, tree_obs[e, t_tree, f], color=colour, lw=1.4, ls="--")
        ax.set_title(name)
        ax.set_xlabel("time step")
        ax.set_ylabel(name)
        ax.grid(alpha=0.25)
    handles = [
        Line2D([], [], color="black", lw=1.4, label="expert"),
        Line2D([], [], color="black", lw=1.4, ls="--", label="tree"),
        *[
            Line2D([], [], color=EPISODE_COLOURS[e], lw=3, label=f"start state {e + 1}")
            for e in range(n_shown)
        ],
    ]
    flat[0].legend(handles=handles, fontsize=8, loc="best")

    ax = flat[env.obs_dim]
    positions = np.arange(env.obs_dim)
    ax.bar(positions, per_feature_distance, color="tab:gray")
    ax.set_xticks(positions, env.feature_names, rotation=25, ha="right", fontsize=9)
    ax.set_ylabel("Wasserstein-1 distance\n(in the feature's units)")
    ax.set_title(
        f"expert vs tree visited states, {expert_traj.obs.shape[0]} episodes each\n"
        f"mean {float(np.mean(per_feature_distance)):.4g}"
    )
    ax.grid(alpha=0.25, axis="y")
    for extra in flat[n_panels:]:
        extra.set_visible(False)
    fig.suptitle(
        f"{env.name}: {n_shown} expert and tree episodes from the same start states", fontsize=13
    )
    fig.tight_layout()
    return _save(fig, path)


def _angle_plane(env: EnvSpec) -> bool:
    """Pendulum-like observations ``(cos, sin, angular velocity)``: drawn over (angle, velocity)."""
    return env.obs_dim == 3 and env.feature_names[:2] == ("cos(angle)", "sin(angle)")


def plot_continuous_state_action(
    arrays: TreeArrays, expert, env: EnvSpec, expert_traj: Trajectories, path: Path
) -> Path:
    """Continuous actions: the tree's and the expert's action as a colour scale (the action box
    is the colour range) over the state plane, expert trajectories on top, and their
    difference. Pendulum is drawn over its (angle, angular velocity) plane (the observation is
    ``(cos, sin, angular velocity)``); a 2-D observation over its box."""
    from gailjax.metrics import label_states

    if env.action_space.state_action_map != "values" or env.action_dim != 1:
        raise GailjaxError("plot: the continuous state-action map is for one action dimension")
    mask = np.asarray(expert_traj.mask)
    obs = np.asarray(expert_traj.obs, np.float32)
    if _angle_plane(env):
        x_label, y_label = "angle (rad, 0 = upright)", env.feature_names[2]
        speed = 8.0 if env.name == "Pendulum-v1" else float(np.abs(obs[..., 2]).max() * 1.05)
        gx, gy = np.meshgrid(np.linspace(-np.pi, np.pi, 361), np.linspace(-speed, speed, 241))
        grid = np.stack([np.cos(gx), np.sin(gx), gy], axis=-1).reshape(-1, 3)
        path_x, path_y = np.arctan2(obs[..., 1], obs[..., 0]), obs[..., 2]
    elif env.obs_dim == 2:
        x_label, y_label = env.feature_names
        states = obs[mask]
        (x_lo, x_hi), (y_lo, y_hi) = _observation_box(env, states, 0, 1)
        gx, gy = np.meshgrid(np.linspace(x_lo, x_hi, 361), np.linspace(y_lo, y_hi, 241))
        grid = np.stack([gx, gy], axis=-1).reshape(-1, 2)
        path_x, path_y = obs[..., 0], obs[..., 1]
    else:
        raise GailjaxError(
            f"plot: the continuous state-action map needs 2-D or Pendulum observations, "
            f"{env.name} has {env.obs_dim} features"
        )
    grid = grid.astype(np.float32)
    low, high = env.action_low[0], env.action_high[0]
    tree_action = np.clip(trees.predict(arrays, grid), low, high).reshape(gx.shape)
    expert_action = np.asarray(label_states(expert, grid))[:, 0].reshape(gx.shape)
    fig, axes = plt.subplots(1, 3, figsize=(18.0, 5.0), constrained_layout=True)
    panels = (
        (expert_action, "expert's action", "coolwarm", (low, high)),
        (tree_action, "tree's action (its decision regions)", "coolwarm", (low, high)),
        (
            tree_action - expert_action,
            "tree - expert",
            "PuOr",
            (-(high - low), high - low),
        ),
    )
    for ax, (values, title, cmap, (vmin, vmax)) in zip(axes, panels, strict=True):
        mesh = ax.pcolormesh(
            gx, gy, values, cmap=cmap, vmin=vmin, vmax=vmax, shading="auto", rasterized=True
        )
        for e in range(min(obs.shape[0], 10)):
            valid = mask[e]
            ax.plot(path_x[e, valid], path_y[e, valid], ".", color="black", ms=1.2, alpha=0.5)
        ax.set_xlabel(x_label)
        ax.set_ylabel(y_label)
        ax.set_title(title)
        bar = fig.colorbar(mesh, ax=ax)
        bar.set_label(env.action_names[0])
    fig.suptitle(f"{env.name}: actions over the state plane (dots: expert episodes)")
    return _save(fig, path)


def plot_state_action_map(arrays, expert, env: EnvSpec, expert_traj: Trajectories, path: Path):
    """The state-action map the action space calls for: decision regions by colour (discrete
    actions, :func:`plot_state_action`) or the action as a colour scale beside the expert's
    (a box, :func:`plot_continuous_state_action`)."""
    if env.action_space.state_action_map == "values":
        return plot_continuous_state_action(arrays, expert, env, expert_traj, path)
    return plot_state_action(arrays, env, expert_traj, path)
