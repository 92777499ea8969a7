"""Reading the JSON files of a folder a user hands us (a run's ``state.json`` and ``config.json``, a
reproduction job's ``result.json``): one line naming the file when it cannot be used.

``json.loads(path.read_text())`` says ``Expecting value: line 1 column 1 (char 0)`` of a truncated
file and nothing of which one; a ``[]`` or ``7`` where an object belongs fails later, as an
AttributeError or a TypeError with a traceback. :func:`read_json_object` raises a
:class:`~agents.common.errors.CorruptModelError` (a ``ValueError``: the command line's one-line
error, exit status 2) that names the file in every case.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from agents.common.errors import CorruptModelError, ModelFileError


def read_json_object(path: str | os.PathLike[str], what: str = "file") -> dict[str, Any]:
    """The JSON object in ``path``.

    :param what: what the file is, for the message (``"run state"``, ``"run config"``, ...).
    :raises ModelFileError: the file does not exist or cannot be read (the OS's reason).
    :raises CorruptModelError: it is not UTF-8 JSON (empty, truncated, edited), or it holds another
        JSON value than an object.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ModelFileError(f"{path}: the {what} does not exist") from None
    except UnicodeDecodeError:
        raise CorruptModelError(f"{path}: the {what} is not JSON (not UTF-8 text; damaged?)") from None
    except OSError as exc:
        raise ModelFileError(f"{path}: the {what} cannot be read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:               # JSONDecodeError
        if not text.strip():
            raise CorruptModelError(f"{path}: the {what} is empty (truncated?)") from None
        raise CorruptModelError(f"{path}: the {what} is not valid JSON ({exc}; truncated or edited?)") from None
    except RecursionError:
        raise CorruptModelError(f"{path}: the {what} is nested too deeply to be read") from None
    if not isinstance(data, dict):
        raise CorruptModelError(f"{path}: the {what} must be a JSON object, got {json_kind(data)}")
    return data


def json_kind(value: Any) -> str:
    """``an array``, ``a number``, ...: the JSON name of a parsed value, for messages."""
    kinds = ((bool, "a boolean"), (int, "a number"), (float, "a number"), (str, "a string"), (list, "an array"),
             (dict, "an object"))
    if value is None:
        return "null"
    return next((name for kind, name in kinds if isinstance(value, kind)), type(value).__name__)
