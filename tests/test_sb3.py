"""SB3 experts without PyTorch: gailjax's JAX network against what PyTorch computed.

The fixtures in tests/data/sb3 were made by tests/data/make_sb3_fixtures.py (SB3 + PyTorch, in a
separate venv): each NAME.zip is what ``model.save`` wrote, NAME.npz holds fixed states, the
network's action values PyTorch computed on them and ``model.predict(deterministic=True)``; for
Box actions (``--box``) the predicted actions and, for SAC/TD3/DDPG, the critic's Q(s, a).
PyTorch is not needed (nor imported) here.
"""

import base64
import io
import json
import os
import pickle
import re
import sys
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gailjax as gj
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.experts.sb3 import read_sb3
from gailjax.experts.zoo import resolve_expert

DATA = Path(__file__).parent / "data" / "sb3"

# fixture -> (environment, algorithm gailjax reports, kind of values, activation)
MODELS = {
    "dqn_cartpole": ("CartPole-v1", "DQN", "q_values", "relu"),
    "dqn_acrobot_tanh": ("Acrobot-v1", "DQN", "q_values", "tanh"),
    "ppo_cartpole": ("CartPole-v1", "PPO", "logits", "tanh"),
    "a2c_acrobot": ("Acrobot-v1", "A2C", "logits", "tanh"),
    "ppo_mountaincar_vecnormalize": ("MountainCar-v0", "PPO", "logits", "relu"),
    "qrdqn_cartpole": ("CartPole-v1", "QR-DQN", "q_values", "relu"),
}
# Box actions: fixture -> (environment, algorithm gailjax reports, activation, has a critic)
BOX_MODELS = {
    "sac_pendulum": ("Pendulum-v1", "SAC", "relu", True),
    "td3_pendulum": ("Pendulum-v1", "TD3", "relu", True),
    "ddpg_pendulum": ("Pendulum-v1", "DDPG", "tanh", True),
    "ppo_pendulum": ("Pendulum-v1", "PPO", "tanh", False),
    "a2c_pendulum": ("Pendulum-v1", "A2C", "tanh", False),
    "ppo_pendulum_sde_squash": ("Pendulum-v1", "PPO", "tanh", False),
    "ppo_pendulum_continuous": ("Pendulum-v1", "PPO", "tanh", False),
    "sac_mountaincarcontinuous_vecnormalize": ("MountainCarContinuous-v0", "SAC", "relu", True),
}


def _vecnormalize(name):
    path = DATA / f"{name}.vecnormalize.pkl"
    return path if path.exists() else None


def _values_and_actions(expert, states):
    states = jnp.asarray(states)
    values = jax.jit(jax.vmap(expert.values))(states)
    actions = jax.jit(jax.vmap(lambda o: expert.act(o, jax.random.key(0))))(states)
    return np.asarray(values), np.asarray(actions)


def _edited_zip(src: Path, dst: Path, edit_data=None, members=None) -> Path:
    """A copy of an SB3 zip with its data JSON edited and/or members replaced."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            content = zin.read(name)
            if name == "data" and edit_data is not None:
                data = json.loads(content)
                edit_data(data)
                content = json.dumps(data).encode()
            if members and name in members:
                content = members[name]
            zout.writestr(name, content)
    return dst


@pytest.mark.parametrize("name", list(MODELS))
def test_network_matches_pytorch_and_predict(name):
    env, algorithm, kind, activation = MODELS[name]
    ref = np.load(DATA / f"{name}.npz")
    expert = gj.expert_from_sb3(DATA / f"{name}.zip", vecnormalize=_vecnormalize(name), env=env)
    assert expert.kind == kind
    assert algorithm in expert.name
    assert read_sb3(DATA / f"{name}.zip").activation == activation
    values, actions = _values_and_actions(expert, ref["states"])
    np.testing.assert_allclose(values, ref["values"], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(actions, ref["actions"])
    assert len(np.unique(ref["actions"])) > 1  # the fixture can tell a wrong argmax


def _box_actions(expert, states):
    return np.asarray(
        jax.jit(jax.vmap(lambda o: expert.act(o, jax.random.key(0))))(jnp.asarray(states))
    )


def _q(expert, states, actions):
    return np.asarray(jax.jit(jax.vmap(expert.q_value))(jnp.asarray(states), jnp.asarray(actions)))


@pytest.mark.parametrize("name", list(BOX_MODELS))
def test_box_network_matches_predict_and_the_critic(name):
    env, algorithm, activation, has_critic = BOX_MODELS[name]
    ref = np.load(DATA / f"{name}.npz")
    expert = gj.expert_from_sb3(DATA / f"{name}.zip", vecnormalize=_vecnormalize(name), env=env)
    assert expert.kind == "continuous" and not expert.has_values
    assert f"SB3 {algorithm} expert" in expert.name
    assert read_sb3(DATA / f"{name}.zip").activation == activation
    actions = _box_actions(expert, ref["states"])
    assert actions.shape == ref["actions"].shape == (len(ref["states"]), 1)
    np.testing.assert_allclose(actions, ref["actions"], rtol=1e-5, atol=1e-5)
    assert np.ptp(ref["actions"]) > 1e-3  # the fixture can tell a constant action
    assert expert.has_critic == has_critic
    if has_critic:
        q = _q(expert, ref["states"], ref["q_actions"])
        np.testing.assert_allclose(q, ref["q"], rtol=1e-5, atol=1e-5)
        q_policy = _q(expert, ref["states"], actions)
        np.testing.assert_allclose(q_policy, ref["q_policy"], rtol=1e-5, atol=1e-5)
        assert np.ptp(ref["q"]) > 1e-2


def test_what_predict_does_to_the_mean_clip_or_squash():
    """PPO/A2C: predict clips the Gaussian's mean to the box (these fixtures' means reach past
    [-2, 2]); gSDE with squash_output, SAC and TD3: unscale(tanh(mean))."""
    for name in ("ppo_pendulum", "a2c_pendulum"):
        ref = np.load(DATA / f"{name}.npz")
        assert (np.abs(ref["mean"]) > 2.0).any() and (np.abs(ref["mean"]) < 2.0).any()
        np.testing.assert_allclose(ref["actions"], np.clip(ref["mean"], -2.0, 2.0), atol=1e-6)
        assert not read_sb3(DATA / f"{name}.zip").squash
    for name in ("ppo_pendulum_sde_squash", "sac_pendulum"):
        ref = np.load(DATA / f"{name}.npz")
        np.testing.assert_allclose(ref["actions"], 2.0 * np.tanh(ref["mean"]), atol=1e-5)
        assert read_sb3(DATA / f"{name}.zip").squash
    ref = np.load(DATA / "td3_pendulum.npz")  # TD3's mu ends in its tanh
    np.testing.assert_allclose(ref["actions"], 2.0 * ref["mean"], atol=1e-5)


def test_the_critic_is_sacs_min_over_its_twins_and_td3s_first():
    """SAC's actor maximises min_i Q_i, TD3's and DDPG's q1_forward (qf0): the expert's Q is
    that one, and the fixtures' two critics differ enough to tell which was taken."""
    sac, td3 = np.load(DATA / "sac_pendulum.npz"), np.load(DATA / "td3_pendulum.npz")
    np.testing.assert_array_equal(sac["q"], sac["q_all"].min(axis=1))
    np.testing.assert_array_equal(td3["q"], td3["q_all"][:, 0])
    for ref in (sac, td3):
        assert np.abs(ref["q_all"][:, 0] - ref["q_all"][:, 1]).max() > 1e-2
    assert read_sb3(DATA / "sac_pendulum.zip").critic_reduce == "min"
    network = read_sb3(DATA / "td3_pendulum.zip")
    assert network.critic_reduce == "first" and len(network.critics) == 2
    assert len(read_sb3(DATA / "ddpg_pendulum.zip").critics) == 1


def test_an_sb3_sac_rolls_out_and_its_critic_weighs_states():
    from gailjax import costs

    expert = resolve_expert(f"sb3:{DATA / 'sac_pendulum.zip'}", "Pendulum-v1")  # as the CLI does
    jaxpr = str(jax.make_jaxpr(lambda o: expert.act(o, jax.random.key(0)))(jnp.zeros(3)))
    assert "callback" not in jaxpr
    stats = gj.episode_returns("Pendulum-v1", expert, 0, 2)
    assert np.isfinite(stats.mean) and stats.mean < 0  # Pendulum's rewards are all <= 0
    # VIPER's weights: max_a Q - min_a Q over a grid of the box, from SAC's min-of-twins critic
    states = jnp.asarray(np.load(DATA / "sac_pendulum.npz")["states"][:8])
    spreads = np.asarray(costs.critic_spreads(expert, states))
    assert np.all(np.isfinite(spreads)) and np.all(spreads > 0)


@pytest.mark.slow  # ~25 s on 2 shared cores: compiles DAgger's rollouts for a new expert
def test_an_sb3_sac_extracts_a_tree_with_dagger():
    result = gj.extract(
        "Pendulum-v1",
        f"sb3:{DATA / 'sac_pendulum.zip'}",
        algorithm="dagger",
        depth=1,
        iterations=1,
        episodes_per_iteration=1,
        selection_episodes=1,
        n_eval_episodes=2,
    )
    assert result.extraction.arrays.is_regressor


def test_a_box_expert_on_the_wrong_environment_is_one_line():
    sac = DATA / "sac_pendulum.zip"
    cases = [
        ("MountainCarContinuous-v0", "takes observations of size 3, but MountainCarContinuous"),
        ("CartPole-v1", "has continuous actions, but CartPole-v1 has discrete actions"),
    ]
    for env, message in cases:
        with pytest.raises(GailjaxError, match=re.escape(message)) as info:
            gj.expert_from_sb3(sac, env=env)
        assert "\n" not in str(info.value)
    with pytest.raises(GailjaxError, match="has discrete actions, but Pendulum-v1 has continuous"):
        gj.expert_from_sb3(DATA / "dqn_cartpole.zip", env="Pendulum-v1")


def test_a_box_with_other_bounds_than_the_env_is_refused(tmp_path):
    def wider(data):
        data["action_space"]["low"], data["action_space"]["high"] = "[-3.]", "[3.]"

    edited = _edited_zip(DATA / "td3_pendulum.zip", tmp_path / "wide.zip", wider)
    with pytest.raises(GailjaxError, match=r"acts in \[\(-3.0,\), \(3.0,\)\], but Pendulum-v1"):
        gj.expert_from_sb3(edited, env="Pendulum-v1")
    # without an env it acts in its own box: the same tanh, scaled by 3 instead of 2
    ref = np.load(DATA / "td3_pendulum.npz")
    actions = _box_actions(gj.expert_from_sb3(edited), ref["states"])
    np.testing.assert_allclose(actions, 1.5 * ref["actions"], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda d: d["action_space"].update(low="[-inf]"),
            "the Box action space's bounds [-inf] .. [2.] are not finite with low < high",
        ),
        (
            lambda d: d["action_space"].update(high="two"),
            "cannot read the Box action space's high from its data JSON ('two' is not a",
        ),
        (
            lambda d: d["action_space"].pop("low"),
            "cannot read the Box action space's low from its data JSON (no 'low' entry)",
        ),
        (
            lambda d: d["action_space"].update(low="[-2. -2.]", high="[2. 2.]"),
            "the Box action space has shape (1,) but 2 bounds",
        ),
        (
            lambda d: d["action_space"].update(_shape=[1, 1]),
            "a Box action space of shape (1, 1) is not supported",
        ),
        (
            lambda d: d["action_space"].update(
                {":type:": "<class 'gymnasium.spaces.multi_discrete.MultiDiscrete'>"}
            ),
            "MultiDiscrete actions are not supported; gailjax needs a Discrete or a Box",
        ),
        (
            lambda d: d.pop("action_space"),
            "a SAC network needs a Box action space, and its data JSON names none",
        ),
        (lambda d: d.update(use_sde=True), "SAC with gSDE (use_sde=True) is not supported"),
    ],
)
def test_box_files_that_gailjax_cannot_read_say_why(tmp_path, edit, message):
    edited = _edited_zip(DATA / "sac_pendulum.zip", tmp_path / "sac.zip", edit)
    with pytest.raises(GailjaxError, match="^" + re.escape(f"{edited}: {message}")) as info:
        gj.expert_from_sb3(edited)
    assert "\n" not in str(info.value)


def test_a_tqc_like_critic_is_refused_by_its_weights(tmp_path):
    """A SAC actor beside a critic that is not SB3's ContinuousCritic (sb3-contrib's TQC has
    critic.quantile_critics.*): renaming qf0/qf1 (same length, the pickle stays valid)."""
    with zipfile.ZipFile(DATA / "sac_pendulum.zip") as z:
        pth = z.read("policy.pth")
    inner = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(pth)) as zin, zipfile.ZipFile(inner, "w") as zout:
        for name in zin.namelist():
            content = zin.read(name)
            if name.endswith("data.pkl"):
                content = content.replace(b"critic.qf", b"critic.zq")
            zout.writestr(name, content)
    edited = _edited_zip(
        DATA / "sac_pendulum.zip", tmp_path / "tqc.zip", members={"policy.pth": inner.getvalue()}
    )
    with pytest.raises(GailjaxError, match=r"no SB3 ContinuousCritic \(critic.qf0.\*\)"):
        gj.expert_from_sb3(edited)


def test_the_lunarlander_ppo_expert_loads_and_acts_as_predict():
    """gailjax/experts/zoo/LunarLander-v3.zip (benchmarks/train_lunarlander_sb3.py; its score
    is in LunarLander-v3.sb3.json beside it) against PyTorch's logits and predict's actions."""
    zoo = Path(gj.__file__).parent / "experts" / "zoo"
    record = json.loads((zoo / "LunarLander-v3.sb3.json").read_text())
    assert record["score"]["episodes"] == 100 and record["score"]["mean"] >= 200
    expert = gj.expert_from_sb3(zoo / "LunarLander-v3.zip")
    assert expert.kind == "logits" and expert.obs_dim == 8 and "SB3 PPO expert" in expert.name
    ref = np.load(DATA / "ppo_lunarlander_zoo.npz")
    values, actions = _values_and_actions(expert, ref["states"])
    np.testing.assert_allclose(values, ref["values"], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(actions, ref["actions"])
    assert len(np.unique(ref["actions"])) == 4


def test_pytorch_is_not_needed(monkeypatch):
    """Every fixture, discrete and Box, loads where ``import torch`` fails."""
    assert "torch" not in sys.modules
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch: ImportError
    for name in [*MODELS, *BOX_MODELS]:
        gj.expert_from_sb3(DATA / f"{name}.zip", vecnormalize=_vecnormalize(name))
    read_sb3(DATA / "dqn_cartpole_legacy_pth.zip")


def test_legacy_pytorch_format_reads_the_same_weights():
    """policy.pth in PyTorch's pre-1.6 (not zip) serialisation, as old SB3 files have."""
    legacy = read_sb3(DATA / "dqn_cartpole_legacy_pth.zip")
    current = read_sb3(DATA / "dqn_cartpole.zip")
    for (w1, b1), (w2, b2) in zip(legacy.layers, current.layers, strict=True):
        np.testing.assert_array_equal(w1, w2)
        np.testing.assert_array_equal(b1, b2)


def test_old_gym_file_loads(tmp_path):
    """An SB3 1.x file under gym: gym.spaces class paths, an int action count, no 'start',
    'shape' for '_shape' and the policy kwargs fully pickled. (Constructed by editing a
    gymnasium file's data JSON the way those files differ; we had no old SB3 to write one.)"""

    def to_old_gym(data):
        for key in ("observation_space", "action_space"):
            space = data[key]
            space[":type:"] = space[":type:"].replace("gymnasium.spaces", "gym.spaces")
            space[":serialized:"] = base64.b64encode(b"not for us to unpickle").decode()
            space["shape"] = space.pop("_shape")
            space.pop("low_repr", None)
            space.pop("high_repr", None)
            space.pop("start", None)
            space["np_random"] = "RandomState(MT19937)"
        data["action_space"]["n"] = int(data["action_space"]["n"])
        data.pop("_stats_window_size", None)

    old = _edited_zip(DATA / "dqn_cartpole.zip", tmp_path / "old.zip", to_old_gym)
    ref = np.load(DATA / "dqn_cartpole.npz")
    values, actions = _values_and_actions(gj.expert_from_sb3(old, env="CartPole-v1"), ref["states"])
    np.testing.assert_allclose(values, ref["values"], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(actions, ref["actions"])


def test_vecnormalize_is_applied():
    name = "ppo_mountaincar_vecnormalize"
    ref = np.load(DATA / f"{name}.npz")
    raw = gj.expert_from_sb3(DATA / f"{name}.zip")  # without the statistics: another function
    values, _ = _values_and_actions(raw, ref["states"])
    assert np.abs(values - ref["values"]).max() > 1e-2
    network = read_sb3(DATA / f"{name}.zip", vecnormalize=DATA / f"{name}.vecnormalize.pkl")
    assert network.obs_mean.shape == (2,) and network.clip_obs == 10.0


def test_rollout_is_jitted_without_a_host_callback():
    expert = gj.expert_from_sb3(DATA / "dqn_cartpole.zip", env="CartPole-v1")
    jaxpr = str(jax.make_jaxpr(lambda o: expert.act(o, jax.random.key(0)))(jnp.zeros(4)))
    assert "callback" not in jaxpr
    stats = gj.episode_returns("CartPole-v1", expert, 0, 8)
    assert stats.mean > 50  # it balances: the network, not noise, is acting


def test_activation_from_file_and_override(tmp_path):
    tanh = DATA / "dqn_acrobot_tanh.zip"
    assert read_sb3(tanh, activation="TANH").activation == "tanh"
    with pytest.raises(
        GailjaxError, match=r"dqn_acrobot_tanh.zip: the file says the activation is tanh"
    ):
        read_sb3(tanh, activation="relu")
    with pytest.raises(GailjaxError, match="activation: 'swish' is not one of relu, tanh"):
        read_sb3(tanh, activation="swish")

    def custom(data):
        data["policy_kwargs"]["activation_fn"] = "<class '__main__.MyTanh'>"

    edited = _edited_zip(tanh, tmp_path / "custom.zip", custom)
    with pytest.raises(
        GailjaxError, match=r"custom.zip: its activation is .*MyTanh.*pass it yourself: activation="
    ):
        gj.expert_from_sb3(edited)
    ref = np.load(DATA / "dqn_acrobot_tanh.npz")
    values, _ = _values_and_actions(gj.expert_from_sb3(edited, activation="tanh"), ref["states"])
    np.testing.assert_allclose(values, ref["values"], rtol=1e-5, atol=1e-5)
    # the default of the family where the file gives none: PPO's is tanh, DQN's relu
    assert read_sb3(DATA / "ppo_cartpole.zip").activation == "tanh"
    assert read_sb3(DATA / "dqn_cartpole.zip").activation == "relu"


@pytest.mark.parametrize(
    "name, reason",
    [
        ("ppo_cartpole_dict_obs", "Dict observations (a MultiInputPolicy) are not supported"),
        ("dqn_tiny_cnn", "observations of shape (1, 8, 8) (images, a CnnPolicy) are not"),
    ],
)
def test_unsupported_models_name_the_file_and_the_reason(name, reason):
    path = DATA / f"{name}.zip"
    with pytest.raises(GailjaxError, match="^" + re.escape(f"{path}: {reason}")):
        gj.expert_from_sb3(path)


def test_a_cnn_is_refused_by_its_weights_too(tmp_path):
    """Where the data JSON does not say the observations are images, the weights do."""

    def flat(data):
        data["observation_space"]["_shape"] = [64]

    edited = _edited_zip(DATA / "dqn_tiny_cnn.zip", tmp_path / "cnn.zip", flat)
    with pytest.raises(
        GailjaxError,
        match=r"cnn.zip: the policy has a features extractor with weights \(q_net.features_extractor.cnn",
    ):
        gj.expert_from_sb3(edited)


class _RunsCode:
    """What an attacker pickles: unpickling it calls os.system."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _torch_zip(payload: bytes) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.writestr("archive/data.pkl", payload)
        z.writestr("archive/version", "3\n")
    return buffer.getvalue()


@pytest.mark.parametrize("layout", ["zip", "legacy"])
def test_a_malicious_policy_pickle_is_refused_and_runs_nothing(tmp_path, layout):
    marker = tmp_path / "pwned"
    payload = pickle.dumps({"q_net.q_net.0.weight": _RunsCode(marker)}, protocol=2)
    pth = _torch_zip(payload) if layout == "zip" else payload
    bad = _edited_zip(DATA / "dqn_cartpole.zip", tmp_path / "bad.zip", members={"policy.pth": pth})
    with pytest.raises(GailjaxError) as info:
        gj.expert_from_sb3(bad)
    message = str(info.value)
    assert message.startswith(f"{bad} (policy.pth): refusing to load")
    assert "'posix.system'" in message or "'os.system'" in message
    assert not marker.exists()


def test_a_malicious_vecnormalize_pickle_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "vecnormalize.pkl"
    bad.write_bytes(pickle.dumps(_RunsCode(marker)))
    with pytest.raises(
        GailjaxError, match=f"^{bad}: refusing to load: its pickle asks for '(posix|os).system'"
    ):
        gj.expert_from_sb3(DATA / "ppo_mountaincar_vecnormalize.zip", vecnormalize=bad)
    assert not marker.exists()


def test_damaged_and_missing_files(tmp_path):
    with pytest.raises(GailjaxFileNotFoundError, match="no such SB3 model file"):
        gj.expert_from_sb3(tmp_path / "nope.zip")
    not_zip = tmp_path / "model.zip"
    not_zip.write_bytes(b"hello")
    with pytest.raises(GailjaxError, match=f"^{not_zip}: not a Stable-Baselines3 model file"):
        gj.expert_from_sb3(not_zip)
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("data", "{}")
    with pytest.raises(GailjaxError, match="the zip has no policy.pth"):
        gj.expert_from_sb3(empty)
    cut = _edited_zip(
        DATA / "dqn_cartpole.zip", tmp_path / "cut.zip", members={"policy.pth": b"\x80\x02}q"}
    )
    with pytest.raises(GailjaxError, match=r"cut.zip \(policy.pth\): not a readable PyTorch file"):
        gj.expert_from_sb3(cut)


def test_resolve_expert_checks_the_environment():
    expert = resolve_expert(f"sb3:{DATA / 'dqn_cartpole.zip'}", "CartPole-v1")
    assert expert.kind == "q_values"
    with pytest.raises(
        GailjaxError, match="takes observations of size 4, but Acrobot-v1 gives size 6"
    ):
        resolve_expert(f"sb3:{DATA / 'dqn_cartpole.zip'}", "Acrobot-v1")
    with pytest.raises(GailjaxError, match="--vecnormalize: only an SB3 expert"):
        resolve_expert("zoo", "CartPole-v1", vecnormalize="v.pkl")
    with pytest.raises(GailjaxError, match="'sb3:' needs a path"):
        resolve_expert("sb3:", "CartPole-v1")


def test_older_sb3_shared_layers_come_first(tmp_path):
    """SB3 < 1.8 names the actor-critic's shared layers mlp_extractor.shared_net.*; renaming
    PPO's first policy layer so (same length, so the pickle stays valid) keeps the function."""
    with zipfile.ZipFile(DATA / "ppo_cartpole.zip") as z:
        pth = z.read("policy.pth")
    inner = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(pth)) as zin, zipfile.ZipFile(inner, "w") as zout:
        for name in zin.namelist():
            content = zin.read(name)
            if name.endswith("data.pkl"):
                old, new = b"mlp_extractor.policy_net.0.", b"mlp_extractor.shared_net.0."
                assert content.count(old) == 2  # its weight and bias
                content = content.replace(old, new)
            zout.writestr(name, content)
    edited = _edited_zip(
        DATA / "ppo_cartpole.zip", tmp_path / "shared.zip", members={"policy.pth": inner.getvalue()}
    )
    ref = np.load(DATA / "ppo_cartpole.npz")
    values, actions = _values_and_actions(gj.expert_from_sb3(edited), ref["states"])
    np.testing.assert_allclose(values, ref["values"], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(actions, ref["actions"])


def test_cli_extract_with_vecnormalize_records_it(tmp_path):
    from gailjax import cli

    name = "ppo_mountaincar_vecnormalize"
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--expert", f"sb3:{DATA / f'{name}.zip'}"]
    argv += ["--env", "MountainCar-v0"]
    argv += ["--vecnormalize", str(DATA / f"{name}.vecnormalize.pkl"), "--depth", "1"]
    argv += ["--n-expert-episodes", "1", "--n-eval-episodes", "2", "--out", str(out)]
    assert cli.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["expert"]["vecnormalize"] == str(DATA / f"{name}.vecnormalize.pkl")
    # what `gailjax report` resolves from results.json is the normalised expert
    expert = resolve_expert(
        results["expert"]["spec"], "MountainCar-v0", results["expert"]["vecnormalize"]
    )
    ref = np.load(DATA / f"{name}.npz")
    np.testing.assert_array_equal(_values_and_actions(expert, ref["states"])[1], ref["actions"])


@pytest.mark.slow  # ~20 s on 2 shared cores: compiles BC's rollouts for a new expert
def test_cli_extract_with_an_sb3_sac_on_pendulum(tmp_path):
    from gailjax import cli

    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--expert", f"sb3:{DATA / 'sac_pendulum.zip'}"]
    argv += ["--env", "Pendulum-v1"]
    argv += ["--depth", "1", "--n-expert-episodes", "1", "--n-eval-episodes", "2"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["expert"]["spec"] == f"sb3:{DATA / 'sac_pendulum.zip'}"
    assert results["metrics"]["fidelity_definition"] == "tolerance"
