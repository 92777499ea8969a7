"""Constants shared by the environments, the algorithms and the benchmarks (one definition each).

Fixed instances: instance k of a set with base seed s is the world drawn by
``numpy.random.default_rng(s + k)``, the world an env gives after ``reset(seed=s + k)``.
"""

from __future__ import annotations

#: base seed of the fixed evaluation instances (calibration, ``swarm-hrl eval``, the demo, the
#: lower layer's evaluation); training never draws these seeds
EVAL_SEED = 10_000
#: base seed of the held-out evaluation instances (1000 of them) of the learning measurements
#: (``bench.imitation``, ``bench.full_method``) and of the reproduction's second instance set
HELD_OUT_SEED = 20_000
#: base seed of the tuning instances of ``swarm-hrl tune`` (apart from the evaluation's and the held-out
#: set's, so that no reported result is on the set the knobs were chosen on; above SELECT_SEED's range)
TUNE_SEED = 40_000
#: base seed of the held-out allocation instances of the upper layer's pre-training evaluation
UPPER_EVAL_SEED = 1_000_000
#: base seed of the held-out games on which the upper pre-training may choose its network
#: (``agents.itm.selection``), apart from the evaluation's and the tuning's
SELECT_SEED = 30_000

# The interaction step H between two allocations (paper eq. 21, H = floor(-omega_3 V-hat + H_base)
# clipped to [H_min, H_max]). One definition each; agents.upper.truncation, agents.itm.config,
# the option discount of agents.upper.buffers and every fixed-H fallback read them from here.
#: eq. 21's H_base, the H of a pair with no uncertainty, in the paper's method as first built here
#: (the ``paper`` ablation of ``agents.itm.config``), also the option length that the upper layer's semi-MDP discount
#: counts as one decision (``OptionDictReplayBuffer.h_ref``)
H_BASE: float = 19.0
#: eq. 21's H_min there, the floor of the adaptive H (the shortest of the paper's fixed-H ablation, Fig. 7)
H_MIN: int = 13
#: eq. 21's H_max, the ceiling of the adaptive H (the longest of the paper's fixed-H ablation)
H_MAX: int = 19
#: the full method's range of eq. 21 (ours): the threshold rule re-allocated every H steps wins 89-90%
#: of the selection games at H = 2-8 and 82% at 13-19 (``bench.cadence``,
#: docs/notebook/2026-12-21-cadence.md)
METHOD_H_MIN: int = 4
METHOD_H_MAX: int = 8
#: the scale of the ensemble's V-hat (eq. 20) over which the full method's eqs. 21, 23 and 28 span
#: their ranges (``TruncationConfig.spanning``): the paper preset's cross-training saw 1.3-2.5
V_HAT_SCALE: tuple[float, float] = (1.3, 2.5)
#: the fixed H where nothing sets it: the scenario's ``interaction_step`` (SwarmPath-v0's allocator
#: refresh, so the lower layer's pre-training; SwarmHRL-v0's H until the ensemble first sets one),
#: a HierarchicalPolicy without ``h_fn``, a trained upper layer without an ensemble, and the
#: held-out games that choose phase 1's network; the middle of the paper's ablation (13, 16, 19)
H_FIXED: int = 16

#: the most instances (games, worlds) one count may ask for: the instance counts of the command line
#: (eval, demo, calibrate, the pre-trainings' evaluations, tune) and ITMConfig's. An instance set is
#: played as one batched engine and its seeds are listed, so memory grows with the count; every set
#: in this project has at most 1000 instances, and a count past this bound (a typo) is an error at
#: once rather than a process that grows until the machine runs out of memory
MAX_INSTANCES = 100_000
