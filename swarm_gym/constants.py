"""Constants shared by the environments, the algorithms and the benchmarks (one definition each).

Fixed instances: instance k of a set with base seed s is the world drawn by
``numpy.random.default_rng(s + k)``, the world an env gives after ``reset(seed=s + k)``.
"""

from __future__ import annotations

#: base seed of the fixed evaluation instances (calibration, ``swarm-hrl eval``, the demo, the
#: lower layer's evaluation); training never draws these seeds
EVAL_SEED = 10_000
#: base seed of the tuning instances of ``swarm-hrl tune`` (apart from the evaluation's, so that the
#: reported evaluation is not the set the knobs were chosen on)
TUNE_SEED = 20_000
#: base seed of the held-out allocation instances of the upper layer's pre-training evaluation
UPPER_EVAL_SEED = 1_000_000
#: base seed of the held-out games on which the upper pre-training may choose its network
#: (``agents.hrl.selection``), apart from the evaluation's and the tuning's
SELECT_SEED = 30_000
