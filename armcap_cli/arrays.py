"""Small array helpers shared by the core's dataclasses."""

from __future__ import annotations

import numpy as np


def frozen(a) -> np.ndarray:
    """A read-only copy of `a`: a frozen dataclass's arrays cannot be changed in place."""
    a = np.array(a)
    a.setflags(write=False)
    return a
