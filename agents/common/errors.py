"""Typed errors for files a user hands us: models, bundles, configs.

Every class is a ``ValueError``, so the command line turns each into its one-line
``swarm-hrl <command>: error: ...`` message with exit status 2 (:func:`agents.common.cli.run_parsed`).
A load that raises one of these has changed nothing: no object is returned half-built.
"""

from __future__ import annotations


class ModelFileError(ValueError):
    """A model, bundle or config file cannot be loaded."""


class UnsafeModelError(ModelFileError):
    """The file asks for code to run on load (a pickled entry this loader does not rebuild itself)."""


class CorruptModelError(ModelFileError):
    """The file is truncated, empty, random bytes, or its entries do not parse."""


class BundleError(ModelFileError):
    """A deployment bundle (safetensors + JSON) cannot be loaded."""


class BundleMissingError(BundleError):
    """The bundle folder, or a file its manifest lists, does not exist."""


class BundleCorruptError(BundleError, CorruptModelError):
    """A bundle file is truncated, empty or not what its name says (JSON, safetensors)."""


class BundleHashError(BundleError):
    """A bundle file's sha256 differs from its manifest's (edited or damaged after export)."""


class BundleMetadataError(BundleError):
    """The manifest, config or spec is well-formed JSON but not a bundle of this format."""


class ConfigError(ModelFileError):
    """A configuration file (YAML) is unsafe or names an unknown field, a wrong type or a value out of range."""
