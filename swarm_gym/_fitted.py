"""Fitted calibration values of the presets (written by ``python -m swarm_gym.calibrate --fit``).

Do not edit by hand: rerun the fit. ``CAPTURE_RADIUS_SCALE[(n, k)]`` and ``MAX_STEPS[(n, k)]`` are
the calibrated ``ScenarioConfig.capture_radius_scale`` and ``max_steps`` of the preset with n pursuers,
n evaders and k obstacles; ``FIT`` records how they were fitted and the strongest scripted policy's
win rate (on the n instances and on their first ``subset``) at those values.
"""

CAPTURE_RADIUS_SCALE: dict[tuple[int, int], float] = {
    (10, 4): 0.75,
    (10, 8): 0.725,
    (15, 4): 0.65,
    (15, 8): 0.675,
    (20, 4): 0.55,
    (20, 8): 0.525,
    (25, 4): 0.503,
    (25, 8): 0.5,
    (30, 4): 0.4,
    (30, 8): 0.4,
    (35, 4): 0.46,
    (35, 8): 0.438,
}
MAX_STEPS: dict[tuple[int, int], int] = {
    (10, 4): 300,
    (10, 8): 300,
    (15, 4): 300,
    (15, 8): 300,
    (20, 4): 300,
    (20, 8): 300,
    (25, 4): 300,
    (25, 8): 300,
    (30, 4): 300,
    (30, 8): 300,
    (35, 4): 350,
    (35, 8): 350,
}
FIT: dict[str, object] = {
    "seed": 10000, "n_instances": 100, "subset": 60, "target": 0.7,
    "bands": {4: (0.6, 0.8), 8: (0.55, 0.85)}, "floor_max": 0.1,
    "strongest": {
        (10, 4): ('expert-system', 0.68, 0.6833333333333333),
        (10, 8): ('expert-system', 0.68, 0.6333333333333333),
        (15, 4): ('heuristic', 0.69, 0.7),
        (15, 8): ('heuristic', 0.69, 0.6833333333333333),
        (20, 4): ('heuristic', 0.69, 0.6666666666666666),
        (20, 8): ('heuristic', 0.67, 0.65),
        (25, 4): ('heuristic', 0.69, 0.6666666666666666),
        (25, 8): ('heuristic', 0.69, 0.6166666666666667),
        (30, 4): ('heuristic', 0.71, 0.7333333333333333),
        (30, 8): ('heuristic', 0.69, 0.6833333333333333),
        (35, 4): ('heuristic', 0.7, 0.7),
        (35, 8): ('heuristic', 0.7, 0.75),
    },
}
