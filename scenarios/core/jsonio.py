"""Strict JSON (RFC 8259) for every file the scripts write: no NaN or Infinity, ever.

:func:`strict` turns numpy arrays and scalars into plain lists and numbers and non-finite
floats into null; :func:`write_json` writes through a temporary name and renames, so a file
is either complete or absent, and refuses NaN (``allow_nan=False``) so that it cannot come back.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np


def strict(x):
    """``x`` with numpy types as plain Python and NaN / ±inf as None (recursively)."""
    if isinstance(x, dict):
        return {str(k): strict(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [strict(v) for v in x]
    if isinstance(x, np.ndarray):
        return strict(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: Path, data) -> Path:
    """Write ``strict(data)`` to ``path`` (folders made), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(strict(data), indent=1, allow_nan=False) + "\n")
    tmp.replace(path)
    return path
