"""The packaged configuration files, installed with the package (``package_data`` in setup.cfg).

- ``imvedqn.yml``, ``maddpg.yml``: rl-baselines3-zoo hyperparameters of the two layers
  (``swarm-hrl zoo train --conf-file imvedqn.yml``);
- ``itm.yml``: an ITM run as a config file, the quick preset written out
  (``swarm-hrl train --config itm.yml``).

The YAML files in this folder are the only copies: a checkout reads them here, an install from
its site-packages. The commands find them by file name where no such path exists
(:func:`agents.itm.config_file.find_config`); this package only lists them and imports nothing.
"""

from __future__ import annotations

from pathlib import Path

#: the suffixes of a packaged config file
SUFFIXES = (".yml", ".yaml")
FOLDER = Path(__file__).resolve().parent


def names() -> list[str]:
    """The file names of the packaged configs, sorted."""
    return sorted(p.name for p in FOLDER.iterdir() if p.suffix in SUFFIXES and p.is_file())


def path(name: str) -> Path:
    """The packaged config file ``name`` (one of :func:`names`).

    :raises KeyError: no packaged config has that name.
    """
    if name not in names():
        raise KeyError(name)
    return FOLDER / name


__all__ = ["FOLDER", "SUFFIXES", "names", "path"]
