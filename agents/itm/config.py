"""The configuration of an ITM run (Algorithm 1): one typed field per budget and switch, presets
and ablations, and ``KEY=VALUE`` overrides from the command line."""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field, fields
from typing import Any

from agents.common.sharing import ACTION_HEADS
from agents.upper.hyperparameters import (
    ENSEMBLE_DEFAULTS,
    UPPER_DEFAULTS,
    EnsembleConfig,
    UpperHyperparameters,
    check_keys,
)
from agents.upper.pretrain import PRETRAIN_DEFAULTS
from agents.upper.truncation import TruncationConfig
from swarm_gym.constants import H_BASE, H_MAX, H_MIN, MAX_INSTANCES, METHOD_H_MAX, METHOD_H_MIN, V_HAT_SCALE
from swarm_gym.observe_ext import FEATURE_SETS
from swarm_gym.scenario import resolve, scenario_name
from swarm_gym.validation import check_int, check_number

#: the upper layer's hyperparameters that cross-training takes from the pre-training's
#: :data:`~agents.upper.pretrain.PRETRAIN_DEFAULTS` (one definition; the rest of ``upper_kwargs``
#: is cross-training's own)
SHARED_UPPER_HYPERPARAMETERS = ("learning_rate", "gamma", "tau", "batch_size", "exploration_final_eps",
                                "exploration_fraction", "policy_kwargs")


#: the full method's eqs. 21, 23 and 28: H in [4, 8], N in [1, 4] and w-hat in [0.1, 1] spanning the
#: V-hat scale (``TruncationConfig.spanning``; docs/notebook/2026-12-21-full-method-v10.md)
METHOD_TRUNCATION: dict[str, Any] = {k: round(v, 3) if isinstance(v, float) else v for k, v in dataclasses.asdict(
    TruncationConfig.spanning(*V_HAT_SCALE, h_min=METHOD_H_MIN, h_max=METHOD_H_MAX)).items()}
#: the paper's method as this project first built it: the paper's rows, phase 1 on eq. 4, the
#: residual pursuit head, H = floor(19 - 4 V-hat) in [13, 19] (Tables II and III at ``9a9622c``)
PAPER_METHOD: dict[str, Any] = dict(features="paper", upper_pretrain="eq4", lower_action_head="residual",
                                    truncation=dict(h_base=H_BASE, omega3=4.0, h_min=H_MIN, h_max=H_MAX))


@dataclass(frozen=True)
class ITMConfig:
    """Budgets and switches of one ITM run.

    :param e_pu: E_pu, upper pre-training episodes (one allocation round each).
    :param e_pl: E_pl, lower pre-training episodes (of every one of ``lower_envs`` worlds).
    :param e_c: E_c, cross-training episodes.
    :param n_instances: size of the pool of random training instances (the paper: 100).
    :param lower_envs: batched worlds of the lower pre-training.
    :param n_worlds: worlds that cross-training plays at once
        (:class:`~swarm_gym.envs.hrl_vec.SwarmHRLVecEnv`); E_c counts the episodes of all of them.
        The upper layer updates once per batched decision step (every ``n_worlds`` decisions), the
        lower layer once per ``lower_train_freq`` lower steps of any world. 1: one world, as
        Algorithm 1 is written. Default 8, by measurement
        (docs/notebook/2026-12-16-batched-cross-training.md): on the paper preset, 3 seeds x 100
        instances, the same final win rate as one world (paired difference 0.0 [-2.8, +2.8]
        points) in 2.6x less cross-training time.
    :param parallel_pretrain: run phases 1 and 2 at once, the upper pre-training in a second
        process (they share nothing; the layers are the same as in turn). Default on: on a 2-core
        machine the two take the time of the longer one (docs/performance.md, "Training time").
    :param pretrain_upper: run phase 1 (False: the ITM/UL ablation).
    :param pretrain_lower: run phase 2 (False: the ITM/LL ablation).
    :param fixed_h: fix H (the paper's H = 13, 16, 19 ablation); None: adaptive (eq. 21).
    :param use_imve: add the IMVE loss (eqs. 26-27) in cross-training.
    :param upper_random_start: SwarmAlloc-v0's ``random_start`` in the upper pre-training: rounds
        start after up to this many steps of greedy pursuit (ours; at t = 0 eq. 43 is nearly additive
        and a model pre-trained only there allocates badly mid-game;
        docs/notebook/2026-12-13-defaults-measured.md).
    :param upper_select_every: every this many phase-1 episodes, play the upper network on held-out
        games over the interception teacher and keep the one that won most (ours; 0: the last
        network, as Algorithm 1; :mod:`agents.itm.selection`,
        docs/notebook/2026-12-20-phase1-selection.md).
    :param upper_select_instances: held-out games per measurement.
    :param features: the upper layer's candidate rows in every phase: ``"paper"`` (eqs. 2-3) or
        ``"extended"`` (ours: the threat-weighted stimulus, crowding, the previous task, the clock
        and the score, :mod:`swarm_gym.observe_ext`).
    :param upper_pretrain: phase 1's objective: ``"eq4"`` (Algorithm 1: double DQN on eq. 4's
        static reward) or ``"imitation"`` (ours: DAgger of the sequential threshold rule,
        :mod:`agents.itm.imitation`; the rule reads the extended rows, the learner its own). Measured:
        docs/notebook/2026-12-21-threshold-rule.md.
    :param imitation_iterations, imitation_games, imitation_updates: the imitation's DAgger
        iterations, games per iteration and gradient steps per iteration.
    :param cross_guard_instances: held-out selection games (seed 30000) on which the final
        cross-trained Q-network must win at least as many as phase 1's, else phase 1's is kept
        (:func:`agents.itm.selection.guard_final_upper`, ours); 0: off.
    :param lower_action_head: the lower actors' head (:func:`agents.lower.pretrain.pretrain_lower`):
        ``"residual"`` (straight-line pursuit plus a bounded correction) or ``"intercept"`` (ours:
        the interception teacher plus a bounded correction that starts at zero; its warm start
        keeps the teacher's rollouts only), or ``"tanh"`` / ``"polar"``.
    :param lower_warm_start: ``"intercept"`` (default, ours) behaviour-clones route interception
        (:class:`~agents.lower.teachers.InterceptPursuit`, the expert system's motion rules from
        eq. 7) before the lower pre-training and anchors the actors to it (see
        :func:`~agents.lower.pretrain.pretrain_lower`); ``"lead"`` clones lead pursuit,
        ``"pursuit"`` straight-line pursuit; None starts from random actors as the paper does
        (measured: docs/notebook/2026-12-13-lower-pretraining.md,
        docs/notebook/2026-12-20-interception-teacher.md).
    :param lower_warm_start_steps: teacher rollout steps of the warm start (None: the teacher's
        entry of :data:`~agents.lower.pretrain.WARM_START_BUDGET`).
    :param lower_warm_start_updates: its behaviour-cloning updates (None: likewise).
    :param lower_train_freq: lower gradient updates every this many lower steps in cross-training.
    :param lower_gradient_steps: gradient steps per lower update.
    :param lower_noise: std of the lower layer's exploration noise in cross-training.
    :param lower_learning_rate: the lower layer's learning rate in cross-training (None: the
        pre-trained model's).
    :param lower_cross_actor: train the lower actors in cross-training (default False: the critics
        only; the actors stay the pre-trained ones, which the cross-training of eq. 13 pulled away
        from interception: docs/notebook/2026-12-20-frozen-lower-actors.md).
    :param lower_batch_size: the lower layer's batch size in cross-training (None: the pre-trained
        model's; its updates start once the cross-training buffer holds one batch).
    :param cross_train_upper: update the upper Q-network in cross-training (both presets; the
        anchor, ``upper_kwargs["anchor_coef"]``, keeps it near the pre-trained allocation, which
        unanchored cross-training scrambled: docs/notebook/2026-12-20-cross-training-anchor.md).
    :param upper_reward_scale: factor on the upper layer's rewards in cross-training (ours). Eq. 22
        puts hundreds of pursuer-steps of path reward into one decision's reward, three orders of
        magnitude above the allocation rewards the upper model was pre-trained on; scaling keeps
        the pre-trained Q-values meaningful (the greedy action is unchanged by a constant factor).
        Default 1 (the paper's); 1e-3 did not help (docs/notebook/2026-12-13-defaults-measured.md).
    :param round_path_weight: factor on eq. 22's ``sum r_path`` term in cross-training
        (:class:`~swarm_gym.envs.hrl.SwarmHRLEnv`'s ``path_weight``; default 0, the paper's 1).
    :param outcome_reward: +/- this at the end of a cross-training episode won / lost by the
        pursuers (``SwarmHRLEnv``'s ``outcome_reward``; default 5, the paper's eq. 22 has none).
    :param round_allo_weight: factor on eq. 22's r_allo terms in cross-training
        (``SwarmHRLEnv``'s ``allo_weight``; default 0, the paper's 1).
    :param arrival_penalty: subtracted per arrival in a cross-training option (``SwarmHRLEnv``'s
        ``arrival_penalty``; default 1, the paper's 0). The defaults make a round's reward its
        captures minus its arrivals, whose episode sum does not grow with the episode's length;
        ``round_path_weight=1, round_allo_weight=1, arrival_penalty=0, outcome_reward=0`` is eq. 22.
    :param end_on_loss: an option ends when an allocated evader leaves play, in cross-training
        (``SwarmHRLEnv``'s ``end_on_loss``; default on, the paper's options run H steps); the
        trained UQ-HRL is then evaluated re-allocating the same way (``refresh_on_loss``), as the
        scripted policies are.
    :param checkpoint_every: cross-training episodes between checkpoints.
    :param upper_kwargs: IMVEDQN arguments for cross-training, fields of
        :class:`~agents.upper.hyperparameters.UpperHyperparameters` (the keys it leaves out take
        their defaults there; :meth:`upper_hyperparameters`): those of
        :data:`SHARED_UPPER_HYPERPARAMETERS` from the pre-training's defaults, with the anchor to
        the pre-trained allocation on (``anchor_coef=5``, :mod:`agents.upper.anchor`).
    :param truncation: TruncationConfig fields (eqs. 21, 23, 28; the rest its defaults, :meth:`truncation_rule`).
    :param ensemble: fields of :class:`~agents.upper.hyperparameters.EnsembleConfig` (the rest its
        defaults, :meth:`ensemble_config`).
    :param overrides: ScenarioConfig overrides for every phase (e.g. ``max_steps``).
    :param option_discount: ``"option"`` (default): gamma^(k / H_base) for an option of k lower
        steps and 1 inside a round (semi-MDP); ``"decision"``: gamma per decision.
    """

    scenario: str = "V10"
    e_pu: int = 300
    e_pl: int = 20
    e_c: int = 60
    n_instances: int = 100
    lower_envs: int = 8
    n_worlds: int = 8
    parallel_pretrain: bool = True
    pretrain_upper: bool = True
    pretrain_lower: bool = True
    fixed_h: int | None = None
    use_imve: bool = True
    upper_random_start: int = 150
    upper_select_every: int = 0
    upper_select_instances: int = 100
    features: str = "extended"
    upper_pretrain: str = "imitation"
    imitation_iterations: int = 3
    imitation_games: int = 64
    imitation_updates: int = 2000
    lower_action_head: str = "intercept"
    cross_guard_instances: int = 300
    lower_warm_start: str | None = "intercept"
    lower_warm_start_steps: int | None = None
    lower_warm_start_updates: int | None = None
    lower_train_freq: int = 8
    lower_gradient_steps: int = 1
    lower_noise: float = 0.05
    lower_learning_rate: float | None = None
    lower_batch_size: int | None = None
    lower_cross_actor: bool = False
    cross_train_upper: bool = True
    upper_reward_scale: float = 1.0
    round_path_weight: float = 0.0
    outcome_reward: float = 5.0
    round_allo_weight: float = 0.0
    arrival_penalty: float = 1.0
    end_on_loss: bool = True
    checkpoint_every: int = 5
    option_discount: str = "option"
    overrides: dict[str, Any] = field(default_factory=dict)
    upper_kwargs: dict[str, Any] = field(default_factory=lambda: dict(
        **copy.deepcopy({k: PRETRAIN_DEFAULTS[k] for k in SHARED_UPPER_HYPERPARAMETERS}),
        buffer_size=50_000, learning_starts=120, gradient_steps=UPPER_DEFAULTS.gradient_steps,
        exploration_initial_eps=0.2, imve_starts=UPPER_DEFAULTS.imve_starts, ensemble_gradient_steps=0,
        anchor_coef=5.0))
    truncation: dict[str, Any] = field(default_factory=lambda: dict(METHOD_TRUNCATION))
    ensemble: dict[str, Any] = field(default_factory=lambda: dict(n_members=ENSEMBLE_DEFAULTS.n_members,
                                                                  hidden_sizes=ENSEMBLE_DEFAULTS.hidden_sizes))

    def __post_init__(self) -> None:
        for name in ("e_pu", "e_pl", "e_c", "lower_envs", "n_worlds", "lower_train_freq", "checkpoint_every"):
            check_int(f"ITMConfig.{name}", getattr(self, name))
        check_int("ITMConfig.upper_select_every", self.upper_select_every, minimum=0)
        check_int("ITMConfig.n_instances", self.n_instances, maximum=MAX_INSTANCES)
        check_int("ITMConfig.upper_select_instances", self.upper_select_instances, maximum=MAX_INSTANCES)
        check_int("ITMConfig.cross_guard_instances", self.cross_guard_instances, minimum=0, maximum=MAX_INSTANCES)
        for name in ("imitation_iterations", "imitation_games", "imitation_updates"):
            check_int(f"ITMConfig.{name}", getattr(self, name), minimum=0 if name == "imitation_iterations" else 1)
        if self.lower_action_head not in ACTION_HEADS:
            raise ValueError(f"ITMConfig.lower_action_head must be one of {', '.join(ACTION_HEADS)}, "
                             f"got {self.lower_action_head!r}")
        if self.features not in FEATURE_SETS:
            raise ValueError(f"ITMConfig.features must be one of {', '.join(FEATURE_SETS)}, got {self.features!r}")
        if self.upper_pretrain not in ("eq4", "imitation"):
            raise ValueError(f"ITMConfig.upper_pretrain must be 'eq4' or 'imitation', got {self.upper_pretrain!r}")
        if self.upper_pretrain == "imitation" and self.upper_select_every:
            raise ValueError("ITMConfig.upper_select_every chooses among eq. 4's phase-1 networks; it does not apply "
                             "to upper_pretrain='imitation' (set it to 0, or upper_pretrain='eq4')")
        if self.fixed_h is not None:
            check_int("ITMConfig.fixed_h", self.fixed_h)
        for name in ("lower_batch_size", "lower_warm_start_steps", "lower_warm_start_updates"):
            if getattr(self, name) is not None:
                check_int(f"ITMConfig.{name}", getattr(self, name))
        if self.lower_learning_rate is not None:
            check_number("ITMConfig.lower_learning_rate", self.lower_learning_rate, minimum=0)
        if self.option_discount not in ("option", "decision"):
            raise ValueError(f"ITMConfig.option_discount must be 'option' or 'decision', got {self.option_discount!r}")
        if not self.pretrain_lower and not self.lower_cross_actor:
            raise ValueError("ITMConfig.lower_cross_actor must be true when pretrain_lower is false: a lower layer "
                             "that was never pre-trained has no actors to keep (the ITM/LL ablation sets both)")
        if isinstance(self.scenario, str):            # any case, one spelling in config.json (scenario_name)
            object.__setattr__(self, "scenario", scenario_name(self.scenario))
        resolve(self.scenario, **self.overrides)
        for name, cls in (("upper_kwargs", UpperHyperparameters), ("ensemble", EnsembleConfig),
                          ("truncation", TruncationConfig)):        # their values are checked where they are used
            check_keys(f"ITMConfig.{name}", _mapping(name, getattr(self, name)), cls)

    def upper_hyperparameters(self) -> UpperHyperparameters:
        """IMVEDQN's hyperparameters in this run's cross-training: ``upper_kwargs`` over
        :class:`~agents.upper.hyperparameters.UpperHyperparameters`' defaults."""
        return UpperHyperparameters.from_kwargs(self.upper_kwargs, "ITMConfig.upper_kwargs")

    def ensemble_config(self) -> EnsembleConfig:
        """The ensemble of this run's world model: ``ensemble`` over
        :class:`~agents.upper.hyperparameters.EnsembleConfig`'s defaults."""
        return EnsembleConfig.from_kwargs(self.ensemble, "ITMConfig.ensemble")

    def truncation_rule(self) -> TruncationConfig:
        """The constants of eqs. 21, 23 and 28 this run's upper layer uses: ``truncation`` over
        :class:`~agents.upper.truncation.TruncationConfig`'s defaults (H_base = ``.h_base`` also
        sets the option discount's ``h_ref``, H_min = ``.h_min`` the bound on decisions per episode)."""
        return TruncationConfig(**self.truncation)

    def to_json(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self), default=list))


def _mapping(name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"ITMConfig.{name} must be a mapping, got {type(value).__name__}")
    return value


PRESETS: dict[str, dict[str, Any]] = {
    # the paper's budgets (Sec. V-A): E_pu = 300, E_pl = 20, E_c = 60, T_l = 300, 100 instances
    "paper": dict(e_pu=300, e_pl=20, e_c=60),
    # the method as its results were measured (docs/results.md, "The full method on V10/V15/V20";
    # results/learning/full_method_V*.md, trained with ``--preset paper --set e_c=30``): the paper's
    # E_pu and E_pl with E_c = 30, half the paper's cross-training, chosen then for the machine's
    # time (docs/notebook/2026-12-21-full-method-v10.md); the reproduction's default, so that its
    # tables show the method that was measured
    "method": dict(e_pu=300, e_pl=20, e_c=30),
    # fits the demo's time on a 2-core machine
    "quick": dict(e_pu=150, e_pl=3, e_c=6, checkpoint_every=2, imitation_iterations=2, imitation_games=32,
                  imitation_updates=1000),
}
ABLATIONS: dict[str, dict[str, Any]] = {
    "none": {},
    # the paper's method as this project first built it: the paper's candidate rows, eq. 4's
    # pre-training, the residual head and H in [13, 19] (pre-trains both layers otherwise)
    "paper": PAPER_METHOD,
    # the full method on the paper's candidate rows (eqs. 2-3) alone, the same imitation and
    # cross-training (bench/full_method.py's "paper" variant, the Learning v2 measurement): it keeps
    # the full method's lower pre-training of the seed and runs a phase 1 of its own
    "paper_rows": dict(features="paper"),
    "ITM/UL": dict(pretrain_upper=False),
    # a lower layer that was never pre-trained has no policy to keep: its actors cross-train
    "ITM/LL": dict(pretrain_lower=False, lower_cross_actor=True),
    "ITM/UL&LL": dict(pretrain_upper=False, pretrain_lower=False, lower_cross_actor=True),
    "H13": dict(fixed_h=13),
    "H16": dict(fixed_h=16),
    "H19": dict(fixed_h=19),
    "noIMVE": dict(use_imve=False),
}


def make_config(preset: str = "quick", ablation: str = "none", **overrides: Any) -> ITMConfig:
    """An ITMConfig from a preset, an ablation and field overrides."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    if ablation not in ABLATIONS:
        raise ValueError(f"unknown ablation {ablation!r}; choose from {sorted(ABLATIONS)}")
    merged: dict[str, Any] = {**PRESETS[preset], **ABLATIONS[ablation]}
    dict_fields = {f.name: f for f in fields(ITMConfig) if f.name in DICT_FIELDS}
    for key, value in overrides.items():
        field_name, _, sub = key.partition(".")
        if not sub:
            merged[key] = value
            continue
        if field_name not in dict_fields:
            raise ValueError(f"{key}: only the dict fields {', '.join(DICT_FIELDS)} take FIELD.KEY overrides")
        base = merged.get(field_name)
        if base is None:
            base = dict_fields[field_name].default_factory()  # type: ignore[misc]
        merged[field_name] = {**copy.deepcopy(base), sub: value}
    return ITMConfig(**merged)


#: ITMConfig fields that are dicts: ``--set upper_kwargs.imve_form=paper`` changes one key of one
DICT_FIELDS = ("upper_kwargs", "truncation", "ensemble", "overrides")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["e_c=10", "outcome_reward=20", "cross_train_upper=false", "upper_kwargs.gamma=0.99"]`` ->
    ITMConfig overrides for :func:`make_config`; values are JSON (numbers, true/false, null, lists,
    objects), anything else a string; ``FIELD.KEY`` sets one key of a dict field."""
    names = {f.name for f in fields(ITMConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        if key.partition(".")[0] in DICT_FIELDS and key.partition(".")[2]:
            pass
        elif key in ("scenario",) or key not in names:
            raise ValueError(f"--set {key}: not an ITMConfig field; choose from {sorted(names - {'scenario'})}")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out
