"""The typed run state (agents/itm/run_state.py): ``state.json`` reads and writes as it did before
it was typed, key for key and in the same order, so that existing run folders resume."""

import json

import pytest

from agents.itm.run_state import RunState, check_state

SHA = "a" * 64
FRESH = {"phase": "upper", "cross_episodes": 0, "seed": 3, "wall_seconds": {}}
CHECKPOINTED = {"phase": "cross", "cross_episodes": 4, "seed": 0, "wall_seconds": {"pretrain": 9.5, "lower": 9.0,
                                                                                    "upper": 7.25, "cross": 3.0},
                "cross_generation": 2, "buffer_sha256": {"upper_buffer.npz": SHA, "lower_buffer.npz": SHA},
                "resume_sha256": None, "lower_steps": 120, "lower_updates": 15, "upper_timesteps": 40}
STATES = {
    "fresh": FRESH,
    "pre-trained": {**FRESH, "phase": "cross", "wall_seconds": {"upper": 1.0, "lower": 2.0}},
    "checkpointed": CHECKPOINTED,
    "stopped exactly": {**CHECKPOINTED, "resume_sha256": {"resume.npz": SHA, "resume.json": SHA}},
    "done, guarded": {**CHECKPOINTED, "phase": "done", "cross_guard": {"cross": 80.0, "pre": 82.0, "kept": "pre",
                                                                        "n_instances": 300, "seed": 30000}},
    # written before checkpoints were folders: no generation, no lower updates
    "old format": {"phase": "done", "cross_episodes": 4, "seed": 0, "wall_seconds": {"cross": 1.0},
                   "buffer_sha256": {"upper_buffer.pkl": SHA}, "resume_sha256": None, "lower_steps": 9150,
                   "upper_timesteps": 13400},
    "a later version's field": {**CHECKPOINTED, "future_field": [1, {"x": None}]},
}


@pytest.mark.parametrize("name", sorted(STATES))
def test_a_state_writes_back_as_it_was_read(name, tmp_path):
    data = STATES[name]
    assert check_state(data, "state.json", e_c=4) is data
    state = RunState.from_json(json.loads(json.dumps(data)))
    path = tmp_path / "state.json"
    state.write(path)
    assert path.read_text() == json.dumps(data, indent=2)             # the same keys, values and order


def test_the_fields_are_typed_and_the_unknown_ones_kept():
    state = RunState.from_json(STATES["a later version's field"])
    assert (state.phase, state.cross_episodes, state.cross_generation, state.lower_updates) == ("cross", 4, 2, 15)
    assert state.resume_sha256 is None and state.buffer_sha256 == {"upper_buffer.npz": SHA, "lower_buffer.npz": SHA}
    assert state.extra == {"future_field": [1, {"x": None}]}
    assert RunState(seed=5).to_json() == {"phase": "upper", "cross_episodes": 0, "seed": 5, "wall_seconds": {}}


def test_a_run_writes_the_state_it_reads(itm_run):
    text = (itm_run / "state.json").read_text()
    assert json.dumps(RunState.from_json(json.loads(text)).to_json(), indent=2) == text


def test_timed_counts_a_phase_that_ends_and_not_one_that_fails():
    state = RunState()
    with state.timed("upper"):
        pass
    with state.timed("upper"):
        pass
    state.add_seconds("lower", 2.5)
    with pytest.raises(KeyboardInterrupt), state.timed("cross"):
        raise KeyboardInterrupt
    assert set(state.wall_seconds) == {"upper", "lower"}
    assert state.wall_seconds["upper"] >= 0.0 and state.wall_seconds["lower"] == 2.5
