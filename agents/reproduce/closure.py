"""The modules a job runs: the static import closure of its function's module within ``agents``.

:func:`import_closure` follows every ``import`` and ``from ... import`` of a module, at its top and
inside its functions (relative ones resolved), and every string constant that names a module of
``agents`` or ``swarm_gym`` (``"agents.upper.imve_dqn"``, ``"agents.reproduce.eval_jobs:eval_job"``):
the code loads some modules by such a name (a model's class from its zip,
:mod:`agents.deploy.model_files`), so a name counts as an import. Each module's parent packages
count too (Python runs their ``__init__`` first). What it cannot see is an import whose name is
built at run time; :mod:`agents.reproduce.keys` keys the whole of ``swarm_gym`` (the environments
are made by their registered names) beside the closure.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Callable, Iterable
from functools import lru_cache
from pathlib import Path

#: the packages whose modules a closure follows
PACKAGES = ("agents", "swarm_gym")
_NAME = re.compile(r"^((?:agents|swarm_gym)(?:\.[A-Za-z_]\w*)*)(?::[A-Za-z_]\w*)?$")


def module_file(name: str, repo: Path) -> Path | None:
    """The source file of module ``name`` under ``repo`` (a package's ``__init__.py``), None if none."""
    base = repo.joinpath(*name.split("."))
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def imported_names(source: str, name: str, is_package: bool) -> set[str]:
    """The modules of :data:`PACKAGES` that module ``name``'s ``source`` imports or names (module
    docstring); a ``from X import Y`` gives ``X`` and ``X.Y`` (Y may be a module)."""
    package = name if is_package else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([base] if base else [])])
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (m := _NAME.match(node.value)):
            out.add(m.group(1))
    return {n for n in out if n.split(".")[0] in PACKAGES}


@lru_cache(maxsize=1024)
def _names_of(path: str, mtime_ns: int, size: int, name: str) -> frozenset[str]:
    return frozenset(imported_names(Path(path).read_text(encoding="utf-8"), name, path.endswith("__init__.py")))


def import_closure(roots: Iterable[str], repo: Path, expand: Callable[[Path], bool] = lambda path: True
                   ) -> dict[str, Path]:
    """Every module of :data:`PACKAGES` that the modules ``roots`` reach, by name, with its file;
    the imports of a module whose file ``expand`` refuses are not followed (it is listed itself)."""
    seen: dict[str, Path] = {}
    todo = list(roots)
    while todo:
        parts = todo.pop().split(".")
        for k in range(1, len(parts) + 1):
            name = ".".join(parts[:k])
            if name in seen or (path := module_file(name, repo)) is None:
                continue
            seen[name] = path
            if not expand(path):
                continue
            st = path.stat()
            todo.extend(_names_of(str(path), st.st_mtime_ns, st.st_size, name))
    return seen


__all__ = ["PACKAGES", "import_closure", "imported_names", "module_file"]
