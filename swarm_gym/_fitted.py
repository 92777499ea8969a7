"""Fitted calibration values of the presets (written by ``python -m swarm_gym.calibrate --fit``).

Do not edit by hand: rerun the fit. ``CAPTURE_RADIUS_SCALE[(n, k)]`` and ``MAX_STEPS[(n, k)]`` are
the calibrated ``ScenarioConfig.capture_radius_scale`` and ``max_steps`` of the preset with n pursuers,
n evaders and k obstacles; ``FIT`` records how they were fitted and the strongest scripted policy's
win rate (on the n instances and on their first ``subset``) at those values.
"""

CAPTURE_RADIUS_SCALE: dict[tuple[int, int], float] = {
    (10, 4): 0.95,
    (10, 8): 1.0,
    (15, 4): 0.899,
    (15, 8): 0.834,
    (20, 4): 0.756,
    (20, 8): 0.748,
    (25, 4): 0.688,
    (25, 8): 0.69,
    (30, 4): 0.591,
    (30, 8): 0.585,
    (35, 4): 0.575,
    (35, 8): 0.57,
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
        (10, 4): ('greedy-lead', 0.68, 0.6666666666666666),
        (10, 8): ('greedy-lead', 0.72, 0.7666666666666667),
        (15, 4): ('greedy-lead', 0.69, 0.7),
        (15, 8): ('greedy-lead', 0.7, 0.6666666666666666),
        (20, 4): ('greedy-lead', 0.7, 0.7),
        (20, 8): ('greedy-lead', 0.7, 0.6),
        (25, 4): ('greedy-lead', 0.69, 0.6333333333333333),
        (25, 8): ('greedy-lead', 0.69, 0.75),
        (30, 4): ('greedy-lead', 0.69, 0.6666666666666666),
        (30, 8): ('greedy-lead', 0.68, 0.7),
        (35, 4): ('greedy-lead', 0.67, 0.7),
        (35, 8): ('greedy-lead', 0.69, 0.7),
    },
}
