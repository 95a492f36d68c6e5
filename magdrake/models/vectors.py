"""Small vector helpers shared by the models, the plant builders and the systems."""
from __future__ import annotations

import numpy as np

__all__ = ["cross3", "unit_vector"]


def unit_vector(v, what: str = "vector", *, dim: int | None = 3, tol: float = 0.0, error=ValueError) -> np.ndarray:
    """``v / |v|`` for a finite vector of ``dim`` entries (any length if None) with ``|v| > tol``.

    Otherwise raises ``error`` (default ValueError) naming ``what``:
    "<what> must be a finite non-zero (3,) vector, got ...".
    """
    a = np.array(v, dtype=float).reshape(-1)
    n = float(np.linalg.norm(a)) if a.size else 0.0
    if (dim is not None and a.shape != (dim,)) or not np.all(np.isfinite(a)) or not n > tol:
        shape = f"({dim},) " if dim is not None else ""
        raise error(f"{what} must be a finite non-zero {shape}vector, got {np.asarray(v).tolist()!r}")
    return a / n


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors: the same products and differences as ``np.cross`` (the same
    value), without its axis handling, which costs ten times the arithmetic for one pair."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
