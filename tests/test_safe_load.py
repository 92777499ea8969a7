"""No code runs from a file a user hands us: pickle payloads planted in every field a loader reaches."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile

import numpy as np
import pytest
import torch as th

from agents.common.errors import BundleError, CorruptModelError, ModelFileError, UnsafeModelError
from agents.deploy.bundle import MANIFEST, read_bundle, sha256
from agents.deploy.model_files import load_layer, load_run_buffer, read_zip_data


class Payload:
    """Unpickling this writes the sentinel file: what an attacker's model would do."""

    def __init__(self, sentinel):
        self.sentinel = str(sentinel)

    def __reduce__(self):
        return (exec, (f"open({self.sentinel!r}, 'w').write('ran')",))


def _b64(sentinel) -> str:
    return base64.b64encode(pickle.dumps(Payload(sentinel))).decode()


def _rewrite_zip(src, dst, replace: dict[str, bytes]):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item.filename, replace.get(item.filename, zin.read(item.filename)))


def _data(path):
    return json.loads(zipfile.ZipFile(path).read("data"))


@pytest.fixture(params=["upper", "lower"])
def model_zip(request, itm_run):
    return request.param, itm_run / f"{request.param}.zip"


def test_plain_sb3_load_runs_the_payload(model_zip, tmp_path):
    """The control: SB3's own load executes a payload in a serialised entry (so the tests below can fail)."""
    from agents.lower import MADDPG
    from agents.upper import IMVEDQN

    kind, src = model_zip
    sentinel = tmp_path / "ran"
    data = _data(src)
    data["lr_schedule"][":serialized:"] = _b64(sentinel)
    _rewrite_zip(src, tmp_path / "m.zip", {"data": json.dumps(data).encode()})
    cls = IMVEDQN if kind == "upper" else MADDPG
    try:
        cls.load(tmp_path / "m.zip", device="cpu")
    except Exception:  # noqa: BLE001  (whether SB3 then fails does not matter: the code already ran)
        pass
    assert sentinel.exists()


def test_every_data_entry_with_a_payload_is_refused_or_ignored(model_zip, tmp_path):
    kind, src = model_zip
    sentinel = tmp_path / "ran"
    data = _data(src)
    outcomes = {}
    for key, value in data.items():
        planted = dict(data)
        if isinstance(value, dict) and ":serialized:" in value:      # keep the readable fields, swap the code
            planted[key] = {**value, ":serialized:": _b64(sentinel)}
        else:                                                         # a plain entry turned into a pickled one
            planted[key] = {":type:": "<class 'builtins.dict'>", ":serialized:": _b64(sentinel)}
        path = tmp_path / f"{key}.zip"
        _rewrite_zip(src, path, {"data": json.dumps(planted).encode()})
        try:
            load_layer(path, kind)
            outcomes[key] = "ignored"
        except ModelFileError as exc:
            assert "\n" not in str(exc)
            outcomes[key] = type(exc).__name__
        assert not sentinel.exists(), f"the payload in {key!r} ran"
    assert outcomes["lr_schedule"] == "ignored" and outcomes["observation_space"] == "ignored"
    assert "UnsafeModelError" in outcomes.values()
    assert all(v in ("ignored", "UnsafeModelError", "CorruptModelError") for v in outcomes.values())


@pytest.mark.parametrize("entry", ["policy.pth", "pytorch_variables.pth"])
def test_pickle_in_the_weights_is_refused(model_zip, tmp_path, entry):
    kind, src = model_zip
    sentinel = tmp_path / "ran"
    blob = tmp_path / "w.pth"
    th.save({"x": Payload(sentinel)}, blob)           # a torch file whose pickle runs code
    _rewrite_zip(src, tmp_path / "m.zip", {entry: blob.read_bytes()})
    with pytest.raises(CorruptModelError, match="does not load"):
        load_layer(tmp_path / "m.zip", kind)
    assert not sentinel.exists()


def test_unknown_pickled_entry_points_to_the_bundle(model_zip, tmp_path):
    kind, src = model_zip
    data = _data(src)
    data["something_new"] = {":type:": "<class 'mymod.Thing'>", ":serialized:": _b64(tmp_path / "ran")}
    _rewrite_zip(src, tmp_path / "m.zip", {"data": json.dumps(data).encode()})
    with pytest.raises(UnsafeModelError, match="swarm-hrl export"):
        load_layer(tmp_path / "m.zip", kind)
    assert not (tmp_path / "ran").exists()


def test_a_disallowed_policy_class_is_refused(itm_run, tmp_path):
    data = _data(itm_run / "upper.zip")
    data["policy_class"]["__module__"] = "evil.module"
    _rewrite_zip(itm_run / "upper.zip", tmp_path / "m.zip", {"data": json.dumps(data).encode()})
    with pytest.raises(UnsafeModelError, match="allowed classes"):
        load_layer(tmp_path / "m.zip", "upper")


def test_a_zip_saved_under_the_old_module_paths_loads(itm_run, tmp_path):
    data = _data(itm_run / "lower.zip")
    data["policy_class"]["__module__"] = "agents.maddpg.policies"          # saved before the move
    data["replay_buffer_class"]["__module__"] = "agents.maddpg.buffers"
    _rewrite_zip(itm_run / "lower.zip", tmp_path / "m.zip", {"data": json.dumps(data).encode()})
    from agents.lower.policies import MADDPGPolicy

    assert type(load_layer(tmp_path / "m.zip", "lower").policy) is MADDPGPolicy


def test_safe_load_equals_the_trusted_load(model_zip):
    from agents.lower import MADDPG
    from agents.upper import IMVEDQN

    kind, src = model_zip
    model = load_layer(src, kind)
    ref = (IMVEDQN if kind == "upper" else MADDPG).load(src, device="cpu")     # our own file: trusted
    a, b = model.policy.state_dict(), ref.policy.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    assert model.observation_space == ref.observation_space and model.action_space == ref.action_space
    assert model.num_timesteps == ref.num_timesteps and type(model.policy) is type(ref.policy)
    assert model.replay_buffer_class is ref.replay_buffer_class


@pytest.mark.parametrize("damage", ["truncated", "empty", "random", "not_json", "no_data"])
def test_damaged_zip_is_a_typed_error(itm_run, tmp_path, damage):
    src = (itm_run / "upper.zip").read_bytes()
    path = tmp_path / "m.zip"
    if damage == "truncated":
        path.write_bytes(src[: len(src) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "random":
        path.write_bytes(np.random.default_rng(0).bytes(len(src)))
    elif damage == "not_json":
        _rewrite_zip(itm_run / "upper.zip", path, {"data": b"{not json"})
    else:
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("policy.pth", b"")
    with pytest.raises(CorruptModelError):
        read_zip_data(path) if damage != "not_json" else load_layer(path, "upper")
    with pytest.raises(CorruptModelError):
        load_layer(path, "upper")


# ---- bundles ---------------------------------------------------------------------------------
def _rehash(b, name):
    m = json.loads((b / MANIFEST).read_text())
    data = (b / name).read_bytes()
    m["files"][name] = {"sha256": sha256(data), "bytes": len(data)}
    (b / MANIFEST).write_text(json.dumps(m))


def test_payloads_in_a_bundle_never_run(itm_bundle, tmp_path):
    sentinel = tmp_path / "ran"
    b = tmp_path / "b"
    shutil.copytree(itm_bundle, b)
    cfg = json.loads((b / "config.json").read_text())
    cfg["scenario_object"] = {":type:": "<class 'x'>", ":serialized:": _b64(sentinel)}   # JSON stays data
    (b / "config.json").write_text(json.dumps(cfg))
    _rehash(b, "config.json")
    read_bundle(b)
    assert not sentinel.exists()
    for name in ("upper.safetensors", "spec.json"):                 # a pickle where data should be
        c = tmp_path / name
        shutil.copytree(itm_bundle, c)
        (c / name).write_bytes(pickle.dumps(Payload(sentinel)))
        _rehash(c, name)
        with pytest.raises(BundleError):
            read_bundle(c)
        assert not sentinel.exists()


# ---- replay buffers ------------------------------------------------------------------------
def test_replay_buffer_is_plain_arrays_and_a_planted_pickle_runs_nothing(itm_run, tmp_path):
    """A checkpoint's buffer is an ``.npz`` read with ``allow_pickle=False`` into the model's own
    buffer: a pickled payload, even under the recorded sha256, is refused and runs nothing."""
    import numpy as np

    from agents.common.errors import CorruptModelError
    from agents.deploy.model_files import file_sha256
    from agents.itm.generations import checkpoint_dir

    sentinel = tmp_path / "ran"
    model = load_layer(itm_run / "upper.zip", "upper")
    run = tmp_path / "run"
    (run / "cross").mkdir(parents=True)
    buf = run / "cross" / "upper_buffer.npz"
    shutil.copy(checkpoint_dir(itm_run) / "upper_buffer.npz", buf)
    load_run_buffer(model, buf, run, file_sha256(buf))               # the run's own file loads
    assert model.replay_buffer.size() > 0
    with np.load(buf, allow_pickle=False) as data:                    # arrays and numbers, nothing else
        assert all(data[name].dtype != object for name in data.files)
    buf.write_bytes(pickle.dumps(Payload(sentinel)))                 # a payload, its sha256 "recorded"
    with pytest.raises(CorruptModelError, match="not a replay buffer"):
        load_run_buffer(model, buf, run, file_sha256(buf))
    np.savez(buf, pos=np.asarray(0), observations=np.array([Payload(sentinel)], dtype=object))
    with pytest.raises(CorruptModelError, match="not a replay buffer"):  # an object array is never unpickled
        load_run_buffer(model, buf, run, file_sha256(buf))
    np.savez(buf, pos=np.asarray(0))                                 # arrays that do not fit
    with pytest.raises(CorruptModelError, match="missing"):
        load_run_buffer(model, buf, run, file_sha256(buf))
    outside = tmp_path / "elsewhere.npz"
    shutil.copy(checkpoint_dir(itm_run) / "upper_buffer.npz", outside)
    with pytest.raises(CorruptModelError, match="outside the run folder"):
        load_run_buffer(model, outside, run, file_sha256(outside))
    assert not sentinel.exists()


def test_eval_with_a_planted_zip_is_a_one_line_error_and_runs_nothing(itm_run, tmp_path, capsys):
    """The hole this file closes: ``swarm-hrl eval --upper FILE.zip`` ran code planted in ``data``."""
    from agents.cli.main import main

    sentinel = tmp_path / "ran"
    data = _data(itm_run / "upper.zip")
    data["exploit"] = {":type:": "<class 'builtins.object'>", ":serialized:": _b64(sentinel)}
    _rewrite_zip(itm_run / "upper.zip", tmp_path / "m.zip", {"data": json.dumps(data).encode()})
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--scenario", "V10", "--n-instances", "1", "--upper", str(tmp_path / "m.zip")])
    assert exc.value.code == 2 and not sentinel.exists()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "error:" in err and "'exploit'" in err and "swarm-hrl export" in err


def test_the_end_to_end_baseline_loads_through_the_safe_loader(itm_run, tmp_path):
    """``reproduce`` plays the end-to-end baseline from a job folder's ``model.zip``
    (``EndToEndPolicy.load``), which called SB3's own load: a payload planted there ran."""
    from agents.baselines.e2e_drl import EndToEndPolicy

    sentinel = tmp_path / "ran"
    data = _data(itm_run / "lower.zip")
    data["exploit"] = {":type:": "<class 'builtins.object'>", ":serialized:": _b64(sentinel)}
    _rewrite_zip(itm_run / "lower.zip", tmp_path / "model.zip", {"data": json.dumps(data).encode()})
    with pytest.raises(UnsafeModelError, match="'exploit'"):
        EndToEndPolicy.load(tmp_path / "model.zip")
    assert not sentinel.exists()
    with pytest.raises(ModelFileError, match="does not exist"):
        EndToEndPolicy.load(tmp_path / "missing.zip")
