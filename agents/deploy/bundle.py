"""The deployment bundle: a trained UQ-HRL as safetensors + JSON, loaded without running any code.

A bundle is a folder::

    manifest.json          {"format": "swarm-hrl-bundle", "version": 1,
                            "files": {name: {"sha256": hex, "bytes": n}, ...}}
    config.json            what the networks were trained for: scenario, H rule (eq. 21), ...
    spec.json              {network: spec} (:meth:`QNetForward.spec`, :meth:`ActorForward.spec`,
                           :meth:`EnsembleVHat.spec`)
    <network>.safetensors  the network's state-dict arrays (``upper``, ``lower``, ``ensemble``)
    <network>.onnx         the same network as an ONNX graph (for runtimes other than this package)

Only data: JSON is parsed by :mod:`json`, the arrays by :mod:`safetensors` (a JSON header and raw
bytes), ONNX files are listed and hashed but never read here. :func:`read_bundle` reads every
file into memory, checks each against the manifest's sha256, parses it and builds every network's
forward before it returns, so a truncated, empty, random or edited file raises a
:class:`~agents.common.errors.BundleError` subclass and nothing is half-loaded.
:func:`write_bundle` writes the whole folder beside its target and renames it into place.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.common.errors import (
    BundleCorruptError,
    BundleError,
    BundleHashError,
    BundleMetadataError,
    BundleMissingError,
)
from agents.common.extras import require
from agents.inference.actor import ActorForward
from agents.inference.ensemble import EnsembleVHat
from agents.inference.qnet import QNetForward

FORMAT = "swarm-hrl-bundle"
VERSION = 1
MANIFEST = "manifest.json"
#: spec["kind"] -> the numpy forward built from it
FORWARDS: dict[str, type] = {QNetForward.KIND: QNetForward, ActorForward.KIND: ActorForward,
                             EnsembleVHat.KIND: EnsembleVHat}
NETWORKS = ("upper", "lower", "ensemble")
_FILE_NAME = re.compile(r"^[a-z][a-z0-9_]*\.(json|safetensors|onnx)$")


def _safetensors() -> Any:
    require("a bundle", "safetensors.numpy", extra="deploy")
    from safetensors import numpy as st_numpy

    return st_numpy


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _reject_constant(name: str) -> None:
    raise ValueError(f"non-finite number {name} (not JSON)")


def parse_json(data: bytes, name: str) -> Any:
    """Strict JSON (no NaN/Infinity) from bytes; BundleCorruptError naming the file otherwise."""
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise BundleCorruptError(f"bundle file {name} is not valid JSON ({exc})") from None


@dataclass(frozen=True)
class Bundle:
    """A loaded bundle: its config, the specs and arrays of its networks, and their forwards."""

    path: Path
    config: dict[str, Any]
    spec: dict[str, dict[str, Any]]
    arrays: dict[str, dict[str, np.ndarray]]
    forwards: dict[str, Any] = field(default_factory=dict)

    def forward(self, network: str) -> Any:
        """The numpy forward of ``network`` ("upper", "lower" or "ensemble")."""
        if network not in self.forwards:
            raise BundleMetadataError(f"bundle {self.path} has no network {network!r} "
                                      f"(it has {sorted(self.forwards)})")
        return self.forwards[network]


def build_forward(network: str, arrays: Mapping[str, np.ndarray], spec: Mapping[str, Any]) -> Any:
    """The forward a spec describes, built and checked on its arrays (BundleMetadataError otherwise)."""
    if not isinstance(spec, Mapping):
        raise BundleMetadataError(f"spec.json[{network!r}] must be an object, got {type(spec).__name__}")
    cls = FORWARDS.get(spec.get("kind"))  # type: ignore[arg-type]
    if cls is None:
        raise BundleMetadataError(f"spec.json[{network!r}]['kind'] must be one of {sorted(FORWARDS)}, "
                                  f"got {spec.get('kind')!r}")
    try:
        fwd = cls(arrays, spec)
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise BundleMetadataError(f"network {network!r} does not match its spec: {exc}") from None
    want = spec.get("n_features", spec.get("obs_dim"))
    got = getattr(fwd, "n_features", getattr(fwd, "obs_dim", None))
    if want is not None and want != got:
        raise BundleMetadataError(f"spec.json[{network!r}] says {want} input features, the arrays have {got}")
    return fwd


# --------------------------------------------------------------------------------------------
def write_bundle(path: str | os.PathLike[str], networks: Mapping[str, tuple[Mapping[str, np.ndarray],
                 Mapping[str, Any]]], config: Mapping[str, Any], extra_files: Mapping[str, bytes] | None = None
                 ) -> Path:
    """Write a bundle folder atomically: staged beside ``path``, then renamed into place.

    :param networks: name -> (state-dict arrays, spec); each is checked by building its forward.
    :param config: JSON-able description of what the networks were trained for.
    :param extra_files: more files (e.g. ``upper.onnx``), listed and hashed in the manifest.
    :raises ValueError: ``path`` exists and is not a bundle (it is never overwritten then).
    """
    st = _safetensors()
    path = Path(path)
    if path.exists() and not (path / MANIFEST).is_file():
        raise ValueError(f"{path} exists and is not a bundle; give a new folder")
    files: dict[str, bytes] = {}
    specs: dict[str, Any] = {}
    for name, (arrays, spec) in networks.items():
        if name not in NETWORKS:
            raise ValueError(f"network names are {NETWORKS}, got {name!r}")
        arr = {k: np.array(v, order="C", copy=True) for k, v in arrays.items()}   # 0-d stays 0-d
        build_forward(name, arr, spec)
        specs[name] = dict(spec)
        files[f"{name}.safetensors"] = st.save(arr)
    files["spec.json"] = json.dumps(specs, indent=2, sort_keys=True, allow_nan=False).encode()
    files["config.json"] = json.dumps(dict(config), indent=2, sort_keys=True, allow_nan=False).encode()
    for name, data in (extra_files or {}).items():
        if not _FILE_NAME.match(name) or name in files or name == MANIFEST:
            raise ValueError(f"bad or repeated bundle file name {name!r}")
        files[name] = bytes(data)
    manifest = {"format": FORMAT, "version": VERSION,
                "files": {n: {"sha256": sha256(d), "bytes": len(d)} for n, d in sorted(files.items())}}
    files[MANIFEST] = json.dumps(manifest, indent=2).encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
    try:
        stage.chmod(0o755)
        for name, data in files.items():
            with open(stage / name, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        old = None
        if path.exists():                      # swap: the old bundle stays whole until the new one is in place
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old."))
            os.replace(path, old / "bundle")
        os.replace(stage, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return path


def _read_manifest(path: Path) -> dict[str, dict[str, Any]]:
    mpath = path / MANIFEST
    if not mpath.is_file():
        raise BundleMissingError(f"{path} is not a bundle: no {MANIFEST}")
    manifest = parse_json(mpath.read_bytes(), MANIFEST)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BundleMetadataError(f"{MANIFEST}['format'] must be {FORMAT!r}")
    if manifest.get("version") != VERSION:
        raise BundleMetadataError(f"{MANIFEST}['version'] must be {VERSION}, got {manifest.get('version')!r}")
    files = manifest.get("files")
    if not isinstance(files, dict) or not files:
        raise BundleMetadataError(f"{MANIFEST}['files'] must list the bundle's files")
    for name, ent in files.items():
        if not isinstance(name, str) or not _FILE_NAME.match(name):
            raise BundleMetadataError(f"{MANIFEST}['files'] names a bad file {name!r}")
        if not (isinstance(ent, dict) and isinstance(ent.get("sha256"), str) and isinstance(ent.get("bytes"), int)):
            raise BundleMetadataError(f"{MANIFEST}['files'][{name!r}] needs sha256 (str) and bytes (int)")
    for need in ("config.json", "spec.json"):
        if need not in files:
            raise BundleMetadataError(f"{MANIFEST}['files'] must list {need}")
    return files


def read_bundle(path: str | os.PathLike[str]) -> Bundle:
    """Load and check a bundle folder (see the module docstring); never runs code from it.

    :raises BundleError: a subclass naming the file and what is wrong with it.
    """
    path = Path(path)
    if not path.exists():
        raise BundleMissingError(f"bundle {str(path)!r} does not exist")
    if not path.is_dir():
        raise BundleMissingError(f"bundle {str(path)!r} must be a folder (from swarm-hrl export)")
    files = _read_manifest(path)
    data: dict[str, bytes] = {}
    for name, ent in files.items():
        fpath = path / name
        if not fpath.is_file():
            raise BundleMissingError(f"bundle file {name} is missing from {path}")
        blob = fpath.read_bytes()
        if len(blob) != ent["bytes"]:
            raise BundleCorruptError(f"bundle file {name} has {len(blob)} bytes, the manifest says {ent['bytes']} "
                                     "(truncated or edited)")
        if sha256(blob) != ent["sha256"]:
            raise BundleHashError(f"bundle file {name} does not match its sha256 in {MANIFEST} (edited or damaged)")
        data[name] = blob
    config = parse_json(data["config.json"], "config.json")
    spec = parse_json(data["spec.json"], "spec.json")
    if not isinstance(config, dict) or not isinstance(spec, dict):
        raise BundleMetadataError("config.json and spec.json must be JSON objects")
    st = _safetensors()
    arrays: dict[str, dict[str, np.ndarray]] = {}
    forwards: dict[str, Any] = {}
    for network, net_spec in spec.items():
        name = f"{network}.safetensors"
        if network not in NETWORKS or name not in data:
            raise BundleMetadataError(f"spec.json names network {network!r}, which has no listed {name}")
        try:
            arrays[network] = dict(st.load(data[name]))
        except Exception as exc:  # safetensors raises its own SafetensorError on a bad header
            raise BundleCorruptError(f"bundle file {name} is not a safetensors file ({exc})") from None
        forwards[network] = build_forward(network, arrays[network], net_spec)
    return Bundle(path=path, config=config, spec=spec, arrays=arrays, forwards=forwards)


__all__ = ["FORMAT", "FORWARDS", "MANIFEST", "NETWORKS", "VERSION", "Bundle", "BundleError", "build_forward",
           "parse_json", "read_bundle", "write_bundle"]
