"""The packages a command needs beyond what it imports at start, checked before it writes anything.

A missing package is :class:`MissingPackageError`, a one-line message that names the package and
where it comes from: an extra of setup.cfg (``deploy`` for bundles and ONNX) or the base install
(TensorBoard, which every training run writes its logs with). It is an ``ImportError`` and a
``ValueError``: code that catches either sees it, and the command line prints it as one line
(``swarm-hrl export: error: ...``, exit status 2; :func:`agents.common.cli.run_parsed`).
"""

from __future__ import annotations

import importlib


class MissingPackageError(ImportError, ValueError):
    """A package that a command needs is not installed; the message says how to install it."""


def install_hint(extra: str) -> str:
    """How to install an extra from a checkout of the package (README, 'Install')."""
    return f"pip install -c constraints.txt '.[{extra}]' in the swarm-hrl checkout"


#: module -> the distribution that brings it, where the names differ
DISTRIBUTIONS = {"torch.utils.tensorboard": "tensorboard", "safetensors.numpy": "safetensors", "rl_zoo3": "rl-zoo3",
                 "yaml": "pyyaml"}


def require(needed_for: str, *modules: str, extra: str | None = None) -> None:
    """Import each of ``modules``, or raise :class:`MissingPackageError` naming every missing one:
    ``needed_for`` needs them, from ``extra`` (None: dependencies of the base install)."""
    missing, reasons = [], []
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            missing.append(DISTRIBUTIONS.get(module, module.split(".")[0]))
            reasons.append(str(exc))
    if not missing:
        return
    names = " and ".join(missing)
    if extra:
        where, hint = f"the '{extra}' extra", install_hint(extra)
    else:
        where, hint = "a dependency of swarm-hrl", f"pip install {' '.join(missing)}"
    verb = "is" if len(missing) == 1 else "are"
    raise MissingPackageError(f"{needed_for} needs {names}, {where}, which {verb} not installed: {hint} "
                              f"({'; '.join(reasons)})", name=missing[0])


def require_tensorboard() -> None:
    """TensorBoard, whose writer every training run logs with (``torch.utils.tensorboard``)."""
    require("training (its TensorBoard logs)", "torch.utils.tensorboard")


__all__ = ["DISTRIBUTIONS", "MissingPackageError", "install_hint", "require", "require_tensorboard"]
