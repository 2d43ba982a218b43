"""Strict JSON for every file the package writes: no ``NaN`` or ``Infinity`` (``null`` instead).

Python's ``json`` writes ``NaN`` for a float NaN, which strict readers (JavaScript's
``JSON.parse``, ``jq``, many JSON libraries) refuse. :func:`dumps` replaces every non-finite
float by ``None`` and numpy scalars and arrays by their Python values, then writes with
``allow_nan=False``; :func:`write_json` writes a file atomically (a crash leaves the old file).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dumps", "plain", "write_json"]


def plain(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` and numpy types as Python's, recursively."""
    if isinstance(value, dict):
        return {
            str(k) if not isinstance(k, (str, int, float, bool)) and k is not None else k: plain(v)
            for k, v in value.items()
        }
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def dumps(value: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``value`` (see :func:`plain`)."""
    return json.dumps(plain(value), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike, value: Any, indent: int | None = 2) -> None:
    """Write :func:`dumps` of ``value`` to ``path`` atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(dumps(value, indent=indent) + "\n")
    os.replace(tmp, path)
