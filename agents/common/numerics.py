"""Finite-number guards shared by the layers: a NaN stops training where it arises, named."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np


class NonFiniteError(ValueError):
    """A NaN or inf in training data or a loss; the message names the quantity and where it arose."""


def check_finite(where: str, **values: Any) -> None:
    """Raise :class:`NonFiniteError` naming ``where`` and the first non-finite entry of ``values``
    (arrays, tensors, numbers, or dicts of them such as Dict observations)."""
    for name, value in values.items():
        if isinstance(value, Mapping):
            check_finite(where, **{f"{name}[{k!r}]": v for k, v in value.items()})
            continue
        if hasattr(value, "detach"):
            value = value.detach().cpu().numpy()
        arr = np.asarray(value)
        if arr.dtype.kind not in "fc":
            continue
        finite = np.isfinite(arr)
        if not finite.all():
            idx = tuple(int(i) for i in np.argwhere(~finite)[0]) if arr.ndim else ()
            raise NonFiniteError(f"{where}: {name} is not finite ({arr[idx].item()!r} at index {idx}); "
                                 "training stopped before it reached the networks")
