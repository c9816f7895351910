"""Small array helpers shared by controllers/ and sim/ (pure numpy)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import DTypeLike


def readonly(a: object, dtype: DTypeLike | None = float) -> np.ndarray:
    """A read-only copy of ``a`` as an array (float by default; ``dtype=None`` keeps a's dtype,
    e.g. complex eigenvalues). The caller's array is never frozen in place."""
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


#: below this largest magnitude the plain sum of squares of a short vector can neither overflow
#: nor underflow, so the norm is the usual √(vᵀv), bit for bit
_PLAIN_RANGE = (1e-140, 1e140)


def vector_norm(v: np.ndarray) -> float:
    """‖v‖₂ of a finite 1-D float vector without intermediate overflow or underflow: √(vᵀv)
    when its largest entry is of ordinary magnitude, else ``math.hypot`` (scaled internally).
    inf only when the norm itself exceeds the largest double. The one norm of twists."""
    m = float(np.max(np.abs(v))) if v.size else 0.0
    if m == 0.0 or _PLAIN_RANGE[0] < m < _PLAIN_RANGE[1]:
        return math.sqrt(float(v @ v))
    return math.hypot(*v.tolist())
