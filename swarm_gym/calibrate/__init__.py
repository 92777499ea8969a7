"""Calibration of the world: win rates of the scripted policies over fixed instances, and the fit.

``python -m swarm_gym.calibrate`` (``swarm-hrl calibrate``) plays every scripted policy (stand-still,
nearest-chase, greedy pursuit, greedy lead) on 100 fixed instances per preset, V10 .. V35 with 4
and 8 obstacles, for the calibrated family and the paper-constant family, and prints win rates
with 95% Wilson intervals, the captured and arrived fractions and the collisions; ``--out
table.md`` / ``table.csv`` writes the table too. All instances of a preset step as one batch.

``--fit`` bisects the calibration knob, ``ScenarioConfig.capture_radius_scale``, per preset so that
the strongest scripted policy wins inside the band (:data:`BANDS`); where the floor (stand-still)
then wins more than 10% by time-outs, the time limit ``max_steps`` (T_l) is raised along
:data:`MAX_STEPS_LADDER` and the radius refitted. The fitted values go into the presets' table,
``swarm_gym/fitted_presets.json`` (data, read by :mod:`swarm_gym.fitted`). A preset already in band
at the paper's radii (scale 1) keeps them. Why these knobs: docs/calibration.md.

One module per job, everything importable from here:

- :mod:`~swarm_gym.calibrate.registry`: the scripted policies, built in and from entry points;
- :mod:`~swarm_gym.calibrate.runner`: the fixed instances (instance k of base seed s is the world
  of ``numpy.random.default_rng(s + k)``; :data:`CALIBRATION_SEED` is ``EVAL_SEED``) and the table
  as data (:class:`CalibrationRow`);
- :mod:`~swarm_gym.calibrate.bands`: the design bands and the bisection, pure functions;
- :mod:`~swarm_gym.calibrate.fit`: the fit of the presets and the table it writes;
- :mod:`~swarm_gym.calibrate.report`: the table as Markdown and CSV;
- :mod:`~swarm_gym.calibrate.cli`: the command line.
"""

from swarm_gym.calibrate.bands import (
    BANDS,
    FIT_RANGE,
    FIT_TARGET,
    FLOOR,
    FLOOR_MAX,
    band_violations,
    bisect_scale,
    choose_scale,
    fit_band,
    in_band,
    strongest,
)
from swarm_gym.calibrate.cli import add_arguments, main, run_from_args
from swarm_gym.calibrate.fit import (
    FIT_SUBSET,
    MAX_STEPS_LADDER,
    fit_preset,
    fit_presets,
    fit_scale,
    fitted_table,
    strongest_rate,
    table_of_fits,
)
from swarm_gym.calibrate.registry import (
    ENTRY_POINT_GROUP,
    POLICIES,
    REFERENCE_GROUP,
    check_policies,
    reference_policies,
    scripted_policies,
)
from swarm_gym.calibrate.report import to_csv, to_markdown, write_table
from swarm_gym.calibrate.runner import (
    CALIBRATION_SEED,
    DEFAULT_SCENARIOS,
    CalibrationRow,
    calibration_table,
    play,
    run_instances,
    scenario_config,
    wins_of,
)
from swarm_gym.fitted import FITTED_PATH
from swarm_gym.stats import wilson_interval

__all__ = [
    "BANDS", "CALIBRATION_SEED", "DEFAULT_SCENARIOS", "ENTRY_POINT_GROUP", "FITTED_PATH", "FIT_RANGE", "FIT_SUBSET",
    "FIT_TARGET", "FLOOR", "FLOOR_MAX", "MAX_STEPS_LADDER", "POLICIES", "REFERENCE_GROUP", "CalibrationRow",
    "add_arguments", "band_violations", "bisect_scale", "calibration_table", "check_policies", "choose_scale",
    "fit_band", "fit_preset", "fit_presets", "fit_scale", "fitted_table", "in_band", "main", "play",
    "reference_policies", "run_from_args", "run_instances", "scenario_config", "scripted_policies", "strongest",
    "strongest_rate", "table_of_fits", "to_csv", "to_markdown", "wilson_interval", "wins_of", "write_table",
]
