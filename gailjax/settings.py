"""The settings of every extractor, and the names the command line offers, importable without
JAX: ``gailjax --help`` builds its flags from these (no JAX, scikit-learn or gymnax import).

A config is a frozen, keyword-only dataclass whose fields carry their own help, choices and
checks (:func:`setting`); ``__post_init__`` checks every field from that metadata, so a bad
value fails where the config is made, with the field's name. The CLI builds its flags from the
same fields (``gailjax.cli``), so each default lives in one place: the config. The algorithms
(``gailjax.algorithms``) import their configs from here.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from gailjax import checks
from gailjax.errors import GailjaxError, GailjaxSettingError, GailjaxTypeError

# the environments (``gailjax.envs`` builds them)
ENV_NAMES: tuple[str, ...] = ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
CONTINUOUS_ENV_NAMES: tuple[str, ...] = ("Pendulum-v1", "MountainCarContinuous-v0")
ALL_ENV_NAMES: tuple[str, ...] = ENV_NAMES + CONTINUOUS_ENV_NAMES

# the evaluation protocol's version (gailjax.protocol): bump when a change makes new numbers
# incomparable with stored ones (keys, fields, definitions); a sweep's store checks its rows
PROTOCOL_VERSION = 2
PAPER_CCP_ALPHA = 0.013  # the paper's cost-complexity pruning of every fit
# ccp_alpha="auto": each fit's pruning chosen on selection episodes (gailjax.pruning)
AUTO_PRUNING = "auto"
SPLITS = ("axis", "oblique", "oblique-node")  # see "oblique splits" in gailjax.trees.fit
PAIRINGS = ("state", "next_state")  # what a stored action is paired with (gailjax.rollout)
COST_FORMULAS = ("viper", "paper_text", "paper_code")  # the action costs (gailjax.costs)
# what `gailjax export --format` writes, and the file it writes by default (gailjax.export)
EXPORT_FORMATS = {"python": "policy.py", "c": "policy.c", "json": "policy.json"}


# what a setting's ``check`` names: the function that validates (and normalises) its value
_CHECKS = {
    "positive": checks.check_positive_int,
    "nonnegative": checks.check_nonnegative,
    "unit": checks.check_unit_interval,
    "flag": checks.check_flag,
    "depth": checks.check_depth,
    "mixing": lambda value, name: _check_mixing(value, name),
    "seed": checks.check_seed,
    "positive_number": lambda value, name: _check_positive_number(value, name),
    "even": lambda value, name: _check_even(value, name),
    "pruning": lambda value, name: check_ccp_alpha(value, name),
}


def check_ccp_alpha(value, name: str = "ccp_alpha"):
    """``"auto"`` (the pruning chosen on selection episodes: :mod:`gailjax.pruning`) or a
    finite float >= 0 (a string of one, as the command line gives it, included)."""
    if isinstance(value, str):
        if value.strip().lower() == AUTO_PRUNING:
            return AUTO_PRUNING
        try:
            value = float(value)
        except ValueError:
            raise GailjaxError(
                f"{name}: expected 'auto' or a finite number >= 0, got {value!r}"
            ) from None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not 0 <= value < float("inf")
    ):
        raise GailjaxError(
            f"{name}: expected a finite value >= 0, got {value!r}; or 'auto' (chosen on "
            "selection episodes)"
        )
    return float(value)


def _check_positive_number(value, name: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not 0 < value < float("inf")
    ):
        raise GailjaxError(f"{name}: expected a finite number > 0, got {value!r}")
    return float(value)


def _check_even(value, name: str) -> int:
    value = checks.check_positive_int(value, name)
    if value < 2 or value % 2:
        raise GailjaxError(f"{name}: expected an even number >= 2 (antithetic pairs), got {value}")
    return value


# the maxima of counts (gailjax.checks, where each is explained): (maximum, what it counts)
EPISODES = (checks.MAX_EPISODES, "episodes")
ROUNDS = (checks.MAX_ROUNDS, "rounds")
STEPS = (checks.MAX_STEPS, "steps")
SAMPLES = (checks.MAX_SAMPLES, "samples")


def setting(
    default,
    help: str,
    *,
    check: str | None = None,
    choices=(),
    cli: bool = True,
    maximum: tuple[int, str] | None = None,
):
    """A config field with its documentation: ``help`` (also the CLI flag's help), ``check``
    (a key of ``_CHECKS``), ``choices`` (allowed values), ``cli`` (False: no CLI flag) and
    ``maximum`` (a count's largest value and what it counts, e.g. :data:`EPISODES`)."""
    meta = {
        "help": help,
        "check": check,
        "choices": tuple(choices),
        "cli": cli,
        "maximum": maximum,
    }
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Settings:
    """A frozen config whose fields are :func:`setting` s, each checked when it is made."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.metadata.get("choices") and value not in f.metadata["choices"]:
                raise GailjaxSettingError(
                    f.name, f"{f.name}: expected one of {f.metadata['choices']}, got {value!r}"
                )
            check = f.metadata.get("check")
            if check and not (value is None and f.default is None):
                try:
                    value = _CHECKS[check](value, f.name)
                    if f.metadata.get("maximum"):
                        value = checks.check_count(value, f.name, *f.metadata["maximum"])
                    object.__setattr__(self, f.name, value)
                except GailjaxError as err:
                    raise GailjaxSettingError(f.name, str(err)) from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def build(cls, config=None, **settings):
        """``config`` (default: the defaults) with ``settings`` replaced; an unknown setting or
        a config of another algorithm is an error naming it."""
        if config is None:
            config = cls()
        elif not isinstance(config, cls):
            raise GailjaxTypeError(
                f"config: expected a {cls.__name__}, got {type(config).__name__}"
            )
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            known = ", ".join(f.name for f in dataclasses.fields(cls))
            raise GailjaxError(f"{cls.__name__}: unknown settings {unknown}; known: {known}")
        return dataclasses.replace(config, **settings) if settings else config


@dataclasses.dataclass(frozen=True, kw_only=True)
class TreeConfig(Settings):
    """The settings every extractor has: the tree's depth and its pruning."""

    depth: int = setting(3, "maximum tree depth (>= 1)", check="depth")
    ccp_alpha: float | str = setting(
        AUTO_PRUNING,
        "cost-complexity pruning of every fit: 'auto' picks, for each fit, the pruned tree of "
        "its pruning path with the best return on selection episodes (ties: fewer leaves), or "
        "a fixed alpha (the paper's 0.013; a regression tree's is in squared action units)",
        check="pruning",
    )
    pruning_episodes: int = setting(
        50,
        "with ccp_alpha 'auto': episodes (the selection stream's own sub-stream) that score "
        "each pruned candidate of a fit, all candidates in one batched rollout",
        check="positive",
        maximum=EPISODES,
    )


def selection_episodes_setting():
    return setting(
        50,
        "episodes that score each candidate tree for selection (and GAIL's early stop): from "
        "the protocol's selection stream, never the reported evaluation",
        check="positive",
        maximum=EPISODES,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class SplitConfig:
    """Extractors whose trees may split on weighted sums of features (oblique splits)."""

    split: str = setting(
        "axis",
        "'oblique': each split may test a weighted sum of two features; 'oblique-node': of "
        "every feature, the linear discriminants of the actions on that split's own states "
        "(depth <= 5; see gailjax.trees.fit)",
        choices=SPLITS,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class IterativeConfig(TreeConfig):
    """Extractors that refit over rounds and choose among the rounds' trees."""

    iterations: int = setting(
        10, "rounds of data collection (one tree each)", check="positive", maximum=ROUNDS
    )
    selection_episodes: int = selection_episodes_setting()


BETA_SCHEDULES = ("constant", "linear", "exponential")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ScheduleConfig:
    """The expert/tree mixture ``beta_i E + (1 - beta_i) T`` of the DAgger family:

    constant:     beta_i = beta                 (beta = 0: the tree alone after the first batch)
    linear:       beta_i = max(0, 1 - i / iterations)
    exponential:  beta_i = decay ** i

    and ``beta_0 = 1`` always (the first round is the expert alone).
    """

    beta_schedule: str = setting(
        "exponential", "mixture schedule (beta_0 = 1)", choices=BETA_SCHEDULES
    )
    beta: float = setting(0.0, "beta of the constant schedule", check="mixing")
    decay: float = setting(0.5, "beta_i = decay**i (the exponential schedule)", check="mixing")

    def beta_at(self, iteration: int, iterations: int) -> float:
        return beta_schedule(self.beta_schedule, iteration, iterations, self.beta, self.decay)


def _check_mixing(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise GailjaxError(f"beta and decay must be in [0, 1], got {name}={value!r}")
    return float(value)


def beta_schedule(schedule: str, iteration: int, iterations: int, beta: float, decay: float):
    """``beta_i`` of :class:`ScheduleConfig`'s schedules (``beta_0 = 1`` always)."""
    checks.check_choice(schedule, BETA_SCHEDULES, "beta_schedule")
    if iteration == 0:
        return 1.0
    if schedule == "constant":
        return beta
    if schedule == "linear":
        return max(0.0, 1.0 - iteration / iterations)
    return decay**iteration


@dataclasses.dataclass(frozen=True, kw_only=True)
class BCConfig(SplitConfig, TreeConfig):
    """Settings of behavioural cloning. The paper's baseline is ``n_expert_episodes=1``."""

    n_expert_episodes: int = setting(
        10,
        "expert episodes to learn from (the expert_data key of --seed: the episodes every "
        "algorithm with the same seed starts from)",
        check="positive",
        maximum=EPISODES,
    )
    pairing: str = setting(
        "state",
        "'next_state' reproduces the original code's shifted (s_{t+1}, a_t) pairs",
        choices=PAIRINGS,
    )
    random_state: int | None = setting(
        None,
        "scikit-learn's random_state (default: the seed), so several trees can be fitted on "
        "the same data",
        check="seed",
        cli=False,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class GAILConfig(SplitConfig, TreeConfig):
    """Settings of one GAIL run; the defaults are the paper's but the pruning (``ccp_alpha``
    "auto", chosen at every refit; the paper's 0.013: ``ccp_alpha=PAPER_CCP_ALPHA``, as the
    sweep's paper preset runs it)."""

    epochs: int = setting(10, "GAIL epochs", check="positive", maximum=ROUNDS)
    disc_steps: int = setting(500, "discriminator steps per epoch", check="positive", maximum=STEPS)
    n_expert_episodes: int = setting(
        1, "expert episodes to learn from (the paper: 1)", check="positive", maximum=EPISODES
    )
    n_extra_episodes: int = setting(
        1,
        "tree episodes labelled by the expert per epoch (with access_to_expert)",
        check="positive",
        maximum=EPISODES,
    )
    selection_episodes: int = selection_episodes_setting()
    own_generator_trajectories: bool = setting(
        False,
        "generator pairs from the tree's own rollouts, not (s, T(s)) on expert states",
        check="flag",
    )
    access_to_expert: bool = setting(
        False,
        "add the tree's visited states, labelled by the expert, each epoch (DAgger step)",
        check="flag",
    )
    sample_with_cost: bool = setting(
        False,
        "resample the pool with replacement, probability proportional to the action cost",
        check="flag",
    )
    discriminate_with_cost: bool = setting(
        False, "give the discriminator the action cost as an extra feature", check="flag"
    )
    cost: str = setting(
        "viper",
        "action cost: max Q - min Q (viper), the paper's text or the paper's code formula",
        choices=COST_FORMULAS,
    )
    pairing: str = setting(
        "state",
        "'next_state' reproduces the original code's shifted (s_{t+1}, a_t) pairs",
        choices=PAIRINGS,
    )
    early_stop: bool = setting(
        True, "stop when a tree matches the expert's selection return", check="flag"
    )
    generator_chunk: int = setting(
        16,
        "episodes per rollout call while collecting tau_G",
        check="positive",
        cli=False,
        maximum=EPISODES,
    )

    @property
    def uses_cost(self) -> bool:
        return self.sample_with_cost or self.discriminate_with_cost

    def expert_capacity(self, max_steps: int) -> int:
        """Room for tau_E at its largest: the initial episodes plus every DAgger step's."""
        extra = self.epochs * self.n_extra_episodes if self.access_to_expert else 0
        return (self.n_expert_episodes + extra) * max_steps


# the settings every member of a lockstep group shares (they fix shapes and compiled code)
SHARED_FIELDS = (
    "epochs",
    "disc_steps",
    "n_expert_episodes",
    "n_extra_episodes",
    "selection_episodes",
    "pruning_episodes",  # a group's pruning candidates are scored in one rollout
    "cost",
    "pairing",
    "generator_chunk",
    "split",  # a group's trees stack: all axis-aligned, or all oblique (one projection shape)
)


class GAILOptions(NamedTuple):
    """GAIL's four options, spelled once: the :class:`GAILConfig` fields of these names, a
    grid run's options (the paper's columns C-F, in this order), and the traced flags of a
    lockstep group (:class:`gailjax.algorithms.gail.Flags`)."""

    own_generator_trajectories: Any = False
    access_to_expert: Any = False
    sample_with_cost: Any = False
    discriminate_with_cost: Any = False

    @property
    def code(self) -> str:
        """``"0101"``: the options as a sweep's run key spells them."""
        return "".join("1" if o else "0" for o in self)


FLAG_FIELDS = GAILOptions._fields


@dataclasses.dataclass(frozen=True, kw_only=True)
class DAggerConfig(SplitConfig, ScheduleConfig, IterativeConfig):
    """Settings of DAgger (the defaults are this project's, as in the comparison table)."""

    episodes_per_iteration: int = setting(
        10,
        "episodes rolled in (and labelled by the expert) per round",
        check="positive",
        maximum=EPISODES,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class AggreVaTeConfig(SplitConfig, ScheduleConfig, IterativeConfig):
    """Settings of AggreVaTe with Monte-Carlo cost-to-go."""

    n_rollins: int = setting(
        256,
        "roll-in episodes (one branched state each) per round",
        check="positive",
        maximum=EPISODES,
    )
    min_weight: float = setting(
        1.0,
        "added to each state's weight max Q - min Q, so states where the actions tie still count",
        check="nonnegative",
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class VIPERConfig(SplitConfig, IterativeConfig):
    """Settings of VIPER (``episodes_per_iteration`` is the VIPER paper's ``n_batch``)."""

    episodes_per_iteration: int = setting(
        10,
        "the tree's episodes per round (VIPER's n_batch)",
        check="positive",
        maximum=EPISODES,
    )
    sample_budget: int = setting(
        20_000,
        "pairs resampled (by Q-gap weight) for each round's fit",
        check="positive",
        maximum=SAMPLES,
    )


class AlgorithmInfo(NamedTuple):
    """An extractor as the command line lists it: name, config class, label, title. The
    function that runs it is in :data:`gailjax.algorithms.ALGORITHMS`."""

    name: str
    config: type[TreeConfig]
    label: str  # as written in prose and tables
    title: str


# the algorithm `gailjax extract` and `gj.extract` run when none is named: chosen by measurement
# (benchmarks/extractors.py over seeds 0-9 at depth 3 on every shipped environment: the best
# median return, then fidelity, then time; the table is on the docs' extractors page)
DEFAULT_ALGORITHM = "dagger"

ALGORITHM_INFO: dict[str, AlgorithmInfo] = {
    a.name: a
    for a in (
        AlgorithmInfo("bc", BCConfig, "BC", "behavioural cloning"),
        AlgorithmInfo("gail", GAILConfig, "GAIL", "the paper's Algorithm 1"),
        AlgorithmInfo("dagger", DAggerConfig, "DAgger", "Ross et al. 2011"),
        AlgorithmInfo("viper", VIPERConfig, "VIPER", "Bastani et al. 2018"),
        AlgorithmInfo("aggrevate", AggreVaTeConfig, "AggreVaTe", "Ross & Bagnell 2014"),
    )
}
