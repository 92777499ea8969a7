"""Input keys of the reproduction's jobs: a finished job is reused only while its inputs are unchanged.

A job's *inputs* are its function name, its keyword arguments (canonical JSON; a path under the
job root is written relative to it, so that a job root that moves keeps its keys), the input keys
of the jobs it waits for (``Job.after``) and a digest of the code it runs. Its *input key* is the
sha256 of those inputs. The runner records both in ``job.json`` in the job's folder when the job
starts; a finished job (``result.json``) whose recorded key is the one its inputs give now is
reused, one whose key differs is *stale*: its folder is set aside whole (``NAME.stale-KEY``, its
checkpoints included, so that nothing of it is resumed or mixed into the new run) and the job runs
again. A change therefore reruns the job whose inputs changed and every job that waits for it,
directly or through others, and nothing else.

The code digest covers the modules that the job runs, sources and data: the import closure of its
function's module and of the runner (``jobs.py``) within ``agents`` (:mod:`agents.reproduce.closure`:
imports at a module's top and inside its functions, and module names written as strings, which
is how a model's class is loaded from its zip), the whole of ``swarm_gym`` (the world, and the
environments that the code makes by their registered names; the fitted scenario presets, say) and
the job function's own module wherever it lives. So an edit of the method's cross-training
reruns the jobs that train and play the method, not the end-to-end baselines' training or the
scripted policies' evaluations, whose modules never import it. Left out even where reached: the
modules that cannot change what a job returns, :data:`UNKEYED`: the command line (``agents/cli/``,
which parses arguments into calls), the reproduction's parent side (``agents/reproduce/`` but the
runner and the job functions' modules: the others build a job's arguments, which are keyed
themselves, or read its results into tables and figures after it has returned; the closure does
not follow their imports either, so that the reproduction package's ``__init__``, which Python
runs first and which imports every experiment, does not pull every job's code into each), the
hyperparameter search (``agents/tune/``), the RL Zoo's registration (``agents/zoo/``) and the
calibration of the presets (``swarm_gym/calibrate``, which writes the presets' data file: that
file is keyed). No module that a job's function imports reaches them (``tests/test_reproduce_keys.py``
walks the imports). A ``.py`` file is digested as its tokens without comments, blank lines and
docstrings, so that editing prose does not rerun hours of training; an edit of anything that runs
does. Package versions are not part of the key (the manifest records them).

A folder written before keys existed has a ``result.json`` and no ``job.json``. It is reused when
the arguments its result records match (a result's top-level field named like an argument, e.g. an
end-to-end job's ``env_steps`` and ``warm_start`` or an ITM job's ``pretrained``), and its key is
recorded then, so that results that ran before this scheme are not rerun by it alone; one whose
recorded arguments differ is stale, and so is one that waits for a job that runs again, or ran
with keys since (:func:`verdicts`: it may hold the evaluation of a model trained again). A folder
without either (an interrupted job of that time) resumes as before.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tokenize
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import agents
import swarm_gym
from agents.common.errors import CorruptModelError
from agents.common.json_files import read_json_object
from agents.reproduce.closure import import_closure, imported_names
from swarm_gym.io import atomic_write_text

#: the recorded inputs of a job (written when it starts)
JOB_FILE = "job.json"
#: bump to re-key every job (a change of what the inputs are)
KEY_VERSION = 1
#: the modules whose edits do not change any job's result (module docstring), relative to the repository
UNKEYED = ("agents/cli/", "agents/reproduce/", "agents/tune/", "agents/zoo/", "swarm_gym/calibrate.py",
           "swarm_gym/calibrate/")
#: ... except these, which a job runs
KEYED_ANYWAY = ("agents/reproduce/jobs.py", "agents/reproduce/closure.py", "agents/reproduce/train_jobs.py",
                "agents/reproduce/baseline_jobs.py", "agents/reproduce/eval_jobs.py")
#: a path under the job root, as it appears in the canonical arguments
JOBS = "<jobs>"


def keyed_files(function: str) -> list[Path]:
    """The files whose contents are part of the inputs of a job that calls ``function``
    (``"module:name"``), in a fixed order (module docstring): the import closure of its module and
    of the runner within ``agents``, every file of ``swarm_gym``, and the module itself."""
    repo = Path(agents.__file__).resolve().parents[1]
    module = function.split(":")[0]
    spec = find_spec(module)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        raise ValueError(f"Job.function: module of {function!r} not found")
    origin = Path(spec.origin).resolve()
    roots = {module, "agents.reproduce.jobs",
             *imported_names(origin.read_text(encoding="utf-8"), module, origin.name == "__init__.py")}
    reached = import_closure(roots, repo, lambda p: _keyed(p.resolve().relative_to(repo).as_posix()))
    files = {p.resolve() for name, p in reached.items() if name.split(".")[0] == "agents"}
    files |= {p for p in Path(swarm_gym.__file__).resolve().parent.rglob("*")
              if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo")}
    out = {p for p in files if _keyed(p.relative_to(repo).as_posix())}
    out.add(origin)
    return sorted(out, key=lambda p: _name(p, repo))


def _keyed(relative: str) -> bool:
    return relative in KEYED_ANYWAY or not relative.startswith(UNKEYED)


def _name(path: Path, repo: Path) -> str:
    return path.relative_to(repo).as_posix() if path.is_relative_to(repo) else path.name


def code_digest(function: str) -> str:
    """sha256 over the names and contents of :func:`keyed_files` (a ``.py`` file's code tokens)."""
    repo = Path(agents.__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in keyed_files(function):
        st = path.stat()
        h.update(f"{_name(path, repo)}\0{_file_digest(str(path), st.st_mtime_ns, st.st_size)}\n".encode())
    return h.hexdigest()


@lru_cache(maxsize=4096)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    """The digest of one file: a ``.py`` file's code tokens, another's bytes (cached while its
    modification time and size stay)."""
    if not path.endswith(".py"):
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return hashlib.sha256("\0".join(code_tokens(Path(path).read_text(encoding="utf-8"))).encode()).hexdigest()


def code_tokens(source: str) -> list[str]:
    """The tokens of Python ``source`` that run: without comments, blank lines and docstrings (a
    string that is a statement by itself), as ``TYPE:text`` (indentation as its type alone)."""
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.ENCODING}
    toks = [t for t in tokenize.generate_tokens(io.StringIO(source).readline) if t.type not in skip]
    bare = {tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}
    out, k = [], 0
    while k < len(toks):
        t, before = toks[k], toks[k - 1].type if k else tokenize.NEWLINE
        after = toks[k + 1].type if k + 1 < len(toks) else tokenize.ENDMARKER
        if t.type == tokenize.STRING and before in bare and after in (tokenize.NEWLINE, tokenize.ENDMARKER):
            k += 2                                     # a docstring and the end of its line
            continue
        out.append(tokenize.tok_name[t.type] if t.type in bare else f"{tokenize.tok_name[t.type]}:{t.string}")
        k += 1
    return out


def relocate(value: Any, root: str | os.PathLike[str]) -> Any:
    """``value`` with every string that is a path under ``root`` written as ``<jobs>/...``, whether
    it names the root as given, resolved, or relative to the working folder."""
    if isinstance(value, Mapping):
        return {k: relocate(v, root) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [relocate(v, root) for v in value]
    if not isinstance(value, str) or os.sep not in value and value != str(root):
        return value
    for prefix in sorted({str(root), str(Path(root).resolve())}, key=len, reverse=True):
        if value == prefix or value.startswith(prefix + os.sep):
            return JOBS + value[len(prefix):]
    try:
        full, base = Path(value).resolve(), Path(root).resolve()
    except (OSError, RuntimeError):                # a loop of links: not a path of ours
        return value
    return JOBS + "/" + full.relative_to(base).as_posix() if full.is_relative_to(base) and full != base else value


def canonical(value: Any, what: str) -> str:
    """Canonical JSON (sorted keys, no spaces); ``what`` names the value in the error."""
    try:
        return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be JSON (finite numbers, strings, lists, objects): {exc}") from None


def job_inputs(job: Any, root: str | os.PathLike[str], after_keys: Mapping[str, str],
               code: str | None = None) -> dict[str, Any]:
    """What a job's input key is the digest of (module docstring); ``code``: its
    :func:`code_digest`, when known."""
    kwargs = json.loads(canonical(relocate(job.kwargs, root), f"Job {job.key!r}: kwargs"))
    return {"version": KEY_VERSION, "function": job.function, "kwargs": kwargs,
            "after": {a: after_keys[a] for a in job.after}, "code": code or code_digest(job.function)}


def input_key(inputs: Mapping[str, Any]) -> str:
    return hashlib.sha256(canonical(inputs, "job inputs").encode()).hexdigest()


def plan_inputs(jobs: Sequence[Any], root: str | os.PathLike[str],
                known: Mapping[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """The inputs of every job, in list order. The key of a job waited for comes from the list,
    else from ``known`` (an earlier stage of the same experiment), else from its folder's
    ``job.json``; a finished job of before keys that is in none of them counts as ``unkeyed:NAME``."""
    keys: dict[str, str] = dict(known or {})
    out: dict[str, dict[str, Any]] = {}
    code = {f: code_digest(f) for f in dict.fromkeys(j.function for j in jobs)}
    for j in jobs:
        for a in j.after:
            if a not in keys:
                recorded = read_recorded(root, a)
                keys[a] = recorded["input_key"] if recorded is not None else f"unkeyed:{a}"
        out[j.key] = job_inputs(j, root, keys, code[j.function])
        keys[j.key] = input_key(out[j.key])
    return out


def read_recorded(root: str | os.PathLike[str], name: str) -> dict[str, Any] | None:
    """The ``job.json`` of job ``name`` (None: none).

    :raises CorruptModelError: naming the file, when it is not a JSON object with an ``input_key``.
    """
    path = Path(root) / name / JOB_FILE
    if not path.exists():
        return None
    recorded = read_json_object(path, "job inputs")
    if not isinstance(recorded.get("input_key"), str):
        raise CorruptModelError(f"{path}: the job inputs have no input_key; remove the file to run the job again")
    return recorded


def record(job_dir: Path, inputs: Mapping[str, Any], adopted: bool = False) -> Path:
    """Write ``job_dir/job.json``: the inputs and their key (``adopted``: a result of before keys)."""
    body = {"input_key": input_key(inputs), "inputs": dict(inputs), **({"adopted": True} if adopted else {})}
    return atomic_write_text(job_dir / JOB_FILE, json.dumps(body, indent=1))


@dataclass(frozen=True)
class Verdict:
    """What a job's folder holds against the job's inputs now.

    :param state: ``current`` (finished with these inputs), ``adopt`` (finished before keys, with
        matching recorded arguments), ``stale`` (ran or started with other inputs), ``resume``
        (started with these inputs, or before keys, not finished) or ``new`` (no folder).
    :param reason: what changed, for a stale job.
    """

    state: str
    reason: str = ""

    @property
    def done(self) -> bool:
        """Finished with these inputs (``current`` or ``adopt``): reused, not run."""
        return self.state in ("current", "adopt")


def verdict(root: str | os.PathLike[str], name: str, inputs: Mapping[str, Any],
            result: Mapping[str, Any] | None) -> Verdict:
    """The :class:`Verdict` of job ``name`` with ``inputs``, whose ``result.json`` holds ``result``."""
    recorded = read_recorded(root, name)
    if recorded is not None:
        if recorded["input_key"] == input_key(inputs):
            return Verdict("current" if result is not None else "resume")
        return Verdict("stale", changes(recorded.get("inputs") or {}, inputs))
    if result is None:
        return Verdict("resume" if (Path(root) / name).exists() else "new")
    wrong = sorted(k for k in inputs["kwargs"] if k in result
                   and canonical(relocate(result[k], root), k) != canonical(inputs["kwargs"][k], k))
    return Verdict("stale", f"arguments {', '.join(wrong)} changed") if wrong else Verdict("adopt")


def verdicts(root: str | os.PathLike[str], jobs: Sequence[Any], inputs: Mapping[str, Mapping[str, Any]],
             results: Mapping[str, Mapping[str, Any] | None]) -> dict[str, Verdict]:
    """The :func:`verdict` of every job, in list order. A folder of before keys is adopted only
    while every job it waits for is of before keys too: one that waits for a job run since may
    hold the evaluation of a model that was trained again."""
    out: dict[str, Verdict] = {}
    for j in jobs:
        v = verdict(root, j.key, inputs[j.key], results[j.key])
        if v.state == "adopt" and not all(_before_keys(root, a, out) for a in j.after):
            v = Verdict("stale", "a job it waits for ran again since")
        out[j.key] = v
    return out


def _before_keys(root: str | os.PathLike[str], name: str, seen: Mapping[str, Verdict]) -> bool:
    """Whether job ``name`` holds a result of before keys (adopted now, or by an earlier run)."""
    if name in seen and seen[name].state != "current":
        return seen[name].state == "adopt"
    recorded = read_recorded(root, name)
    return recorded is None or bool(recorded.get("adopted"))


def changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """``arguments seed, n_instances changed; code changed``: how two inputs differ."""
    parts = []
    if old.get("function") != new.get("function"):
        parts.append("function changed")
    a, b = old.get("kwargs") or {}, new.get("kwargs") or {}
    if names := sorted(k for k in {*a, *b} if canonical(a.get(k), k) != canonical(b.get(k), k)):
        parts.append(f"arguments {', '.join(names)} changed")
    if old.get("after") != new.get("after"):
        parts.append("a job it waits for changed")
    if old.get("code") != new.get("code"):
        parts.append("code changed")
    if old.get("version") != new.get("version"):
        parts.append("key version changed")
    return "; ".join(parts) or "inputs changed"


def set_aside(root: str | os.PathLike[str], name: str) -> Path:
    """Move job ``name``'s folder to ``NAME.stale-KEY`` (KEY: the first 12 digits of its recorded
    key, ``unkeyed`` without one; ``-2``, ``-3``... when taken); returns the new folder."""
    folder = Path(root) / name
    recorded = read_recorded(root, name)
    stem = f"{folder.name}.stale-{recorded['input_key'][:12] if recorded else 'unkeyed'}"
    target, n = folder.with_name(stem), 1
    while target.exists():
        n += 1
        target = folder.with_name(f"{stem}-{n}")
    folder.rename(target)
    return target
