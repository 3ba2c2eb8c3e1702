"""Array type aliases of the solver's annotations (numpy's typed arrays, for mypy --strict)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: a float64 array of any shape (SI values: m, m/s^2, N, s ...)
FloatArray = npt.NDArray[np.float64]
#: an int64 array of any shape (indices, counts)
IntArray = npt.NDArray[np.int64]
