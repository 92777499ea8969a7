"""Nothing in a run folder or a zoo file runs as code while ``swarm-hrl zoo`` hands over to rl-zoo3.

rl-zoo3 (2.x) trusts its files: it reads a run's ``config.yml`` / ``args.yml`` with
``yaml.UnsafeLoader`` (a ``!!python/object/apply`` tag calls any function), calls ``eval()`` on
string hyperparameters and on ``--env-kwargs`` / ``--hyperparams`` values, runs a ``.py`` conf file
with ``exec`` (or imports a module named by it), imports and calls the classes a config names
(``env_wrapper``, ``vec_env_wrapper``, ``callback``, a dotted ``policy``), and unpickles models
(SB3's ``load``), ``VecNormalize`` statistics and replay buffers. :func:`guarded` replaces each of
these, in rl-zoo3's own modules and only while it is active, with a reader that builds plain data
or refuses with a one-line :class:`~agents.common.errors.ConfigError` or ``UnsafeModelError``
(``ValueError`` subclasses, so the command line prints ``swarm-hrl zoo: error: ...``, exit status 2).
"""

from __future__ import annotations

import ast
import importlib
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml

from agents.common.errors import ConfigError, UnsafeModelError
from agents.deploy.model_files import load_sb3_zip
from agents.itm.config_file import find_config

#: packages whose classes a zoo config may name (wrappers, callbacks, policies)
ALLOWED_PACKAGES = ("gymnasium", "stable_baselines3", "sb3_contrib", "rl_zoo3", "swarm_gym", "agents")
_ABSENT = object()


class RunFileLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` plus the two Python tags rl-zoo3's own ``yaml.dump`` writes into a run's
    ``config.yml`` / ``args.yml`` (``collections.OrderedDict``, ``tuple``), built from plain data;
    any other Python tag has no constructor and is refused."""


def _ordered_dict(loader: RunFileLoader, node: yaml.Node) -> OrderedDict:
    # PyYAML writes an OrderedDict as a one-argument call: the list of its [key, value] pairs
    if isinstance(node, yaml.SequenceNode) and len(node.value) == 1 and isinstance(node.value[0], yaml.SequenceNode):
        pairs = loader.construct_sequence(node.value[0], deep=True)
        if all(isinstance(p, list) and len(p) == 2 for p in pairs):
            return OrderedDict((k, v) for k, v in pairs)
    raise yaml.constructor.ConstructorError(None, None, "an OrderedDict that is not a list of pairs", node.start_mark)


RunFileLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)
RunFileLoader.add_constructor("tag:yaml.org,2002:python/tuple",
                              lambda loader, node: tuple(loader.construct_sequence(node, deep=True)))


def load_run_file(stream: Any, Loader: Any = None) -> Any:  # the keyword of yaml.load(f, Loader=...)
    """rl-zoo3's ``yaml.load(f, Loader=yaml.UnsafeLoader)``, read with :class:`RunFileLoader` instead."""
    try:
        return yaml.load(stream, Loader=RunFileLoader)  # noqa: S506 (SafeLoader plus OrderedDict, tuple)
    except (yaml.YAMLError, TypeError) as exc:
        raise ConfigError(f"{getattr(stream, 'name', 'a run file')}: not plain YAML ({' '.join(str(exc).split())}); "
                          "swarm-hrl zoo reads no !!python tag but the OrderedDict and tuple rl-zoo3 writes") from None


class _RunFileYAML:
    """Stands for :mod:`yaml` in the rl-zoo3 modules that read run files: ``load`` is :func:`load_run_file`."""

    load = staticmethod(load_run_file)

    def __getattr__(self, name: str) -> Any:
        return getattr(yaml, name)


def literal(text: str) -> Any:
    """rl-zoo3's ``eval(text)`` of a string hyperparameter or ``KEY:VALUE`` argument: literals only."""
    try:
        return ast.literal_eval(text)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        raise ConfigError(f"{str(text)[:80]!r} is not a Python literal, and swarm-hrl zoo evaluates no code: write a "
                          "YAML mapping instead (e.g. policy_kwargs: {net_arch: [64, 64]})") from None


def allowed_class(name: str) -> type:
    """The class a config names (``module.Class``), from :data:`ALLOWED_PACKAGES` only; the module is
    checked before it is imported, since importing one runs it."""
    module, _, attr = str(name).rpartition(".")
    obj: Any = None
    if module.split(".")[0] in ALLOWED_PACKAGES:
        try:
            obj = getattr(importlib.import_module(module), attr, None)
        except ImportError:
            pass
    if not (isinstance(obj, type) and obj.__module__.split(".")[0] in ALLOWED_PACKAGES):
        raise ConfigError(f"{str(name)[:80]!r} is not a class of {', '.join(ALLOWED_PACKAGES)}; swarm-hrl zoo "
                          "imports and calls no other name from a config")
    return obj


def _checked_wrapper_class(original: Callable[..., Any]) -> Callable[..., Any]:
    def get_wrapper_class(hyperparams: dict[str, Any], key: str = "env_wrapper") -> Any:
        names = hyperparams.get(key) or []
        for name in names if isinstance(names, list) else [names]:
            for one in name if isinstance(name, dict) else [name]:   # {Class: kwargs} or Class
                if not isinstance(one, type):
                    allowed_class(one)
        return original(hyperparams, key)
    return get_wrapper_class


def _yaml_conf_only(original: Callable[..., Any]) -> Callable[..., Any]:
    """rl-zoo3's read of its conf file, for YAML files only; a file name that is no path there names
    a packaged config (``--conf-file imvedqn.yml``, :func:`~agents.itm.config_file.find_config`)."""
    def read_hyperparameters(self: Any) -> Any:
        if not str(self.config).endswith((".yml", ".yaml")):
            raise ConfigError(f"--conf-file {self.config!r}: swarm-hrl zoo reads only YAML conf files (.yml, .yaml); "
                              "rl-zoo3 would run a .py file or import a module")
        self.config = str(find_config(self.config, "--conf-file"))
        return original(self)
    return read_hyperparameters


def _no_replay_pickle(original: Callable[..., Any]) -> Callable[..., Any]:
    def _load_pretrained_agent(self: Any, hyperparams: dict[str, Any], env: Any) -> Any:
        buffer = Path(self.trained_agent).parent / "replay_buffer.pkl"
        if buffer.exists():
            raise UnsafeModelError(f"{buffer} is a pickle; swarm-hrl zoo does not read it: move it away to continue "
                                   "from the model alone")
        return original(self, hyperparams, env)
    return _load_pretrained_agent


def _no_vec_normalize(load_path: str, venv: Any = None) -> Any:
    raise UnsafeModelError(f"{load_path} is a pickle (VecNormalize statistics); swarm-hrl zoo does not read it "
                           "(its configs do not normalize)")


class SafeAlgo:
    """An ``ALGOS`` entry of rl-zoo3's scripts: called, it builds the algorithm; its ``load`` goes
    through :func:`~agents.deploy.model_files.load_sb3_zip` for the launcher's own algorithms and is
    refused for every other (SB3's ``load`` would unpickle the file)."""

    def __init__(self, name: str, cls: type, safe: bool) -> None:
        self.name, self.cls, self.safe = name, cls, safe

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.cls(*args, **kwargs)

    def load(self, path: str, env: Any = None, device: str = "auto", custom_objects: Any = None,
             **overrides: Any) -> Any:
        """The model of ``path``; ``custom_objects`` (rl-zoo3's schedule stand-ins) is not needed:
        the safe loader rebuilds the schedules from the file's numbers."""
        if not self.safe:
            raise UnsafeModelError(f"swarm-hrl zoo loads only imvedqn and maddpg models, through its safe loader; "
                                   f"--algo {self.name} would unpickle {path} (use rl-zoo3 itself for files you trust)")
        return load_sb3_zip(path, self.cls, env=env, device=device, **overrides)


@contextmanager
def guarded(own: Mapping[str, type]) -> Iterator[None]:
    """rl-zoo3's scripts with every code-running read replaced (see the module's docstring), restored
    on exit. ``own``: the ``--algo`` names whose models load through the safe loader."""
    import rl_zoo3
    import rl_zoo3.enjoy as enjoy
    import rl_zoo3.exp_manager as exp_manager
    import rl_zoo3.utils as utils
    from stable_baselines3.common.vec_env import VecNormalize

    manager = exp_manager.ExperimentManager
    algos = {name: SafeAlgo(name, cls, name in own) for name, cls in rl_zoo3.ALGOS.items()}
    patches: list[tuple[Any, str, Any]] = [
        (utils, "yaml", _RunFileYAML()), (enjoy, "yaml", _RunFileYAML()),
        (utils, "eval", literal), (exp_manager, "eval", literal),
        (utils, "get_class_by_name", allowed_class), (exp_manager, "get_class_by_name", allowed_class),
        (utils, "get_wrapper_class", _checked_wrapper_class(utils.get_wrapper_class)),
        (exp_manager, "get_wrapper_class", _checked_wrapper_class(exp_manager.get_wrapper_class)),
        (manager, "read_hyperparameters", _yaml_conf_only(manager.read_hyperparameters)),
        (manager, "_load_pretrained_agent", _no_replay_pickle(manager._load_pretrained_agent)),
        (enjoy, "ALGOS", algos), (exp_manager, "ALGOS", algos),
        (VecNormalize, "load", staticmethod(_no_vec_normalize)),
    ]
    saved = [(owner, name, vars(owner).get(name, _ABSENT)) for owner, name, _ in patches]
    try:
        for owner, name, value in patches:
            setattr(owner, name, value)
        yield
    finally:
        for owner, name, value in reversed(saved):
            if value is _ABSENT:
                delattr(owner, name)
            else:
                setattr(owner, name, value)
