"""Small array helpers shared by controllers/ and sim/ (pure numpy)."""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike


def readonly(a: object, dtype: DTypeLike | None = float) -> np.ndarray:
    """A read-only copy of ``a`` as an array (float by default; ``dtype=None`` keeps a's dtype,
    e.g. complex eigenvalues). The caller's array is never frozen in place."""
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out
