"""Target blocks and row weights shared by the allocators: modes (``"field_force"``, ...), the
degrees of freedom of each block, the reference scales that make the rows commensurate, and
input checks."""
from __future__ import annotations

import numpy as np


#: Default field scale for row weighting, T.
FIELD_REF = 0.01
#: Default gradient scale, T/m (force scale = |m_r| GRADIENT_REF).
GRADIENT_REF = 0.1

_BLOCK_DIM = {"field": 3, "bhat": 3, "torque": 3, "force": 3}
BLOCK_DOF = {"field": 3, "bhat": 2, "torque": 2, "force": 3}  # torque = m x b is normal to m


def parse_mode(mode, allowed):
    if not isinstance(mode, str):
        raise ValueError(f"mode must be a string such as 'field_force', got {mode!r}")
    blocks = tuple(mode.split("_"))
    if not blocks or any(b not in allowed for b in blocks) or len(set(blocks)) != len(blocks):
        raise ValueError(f"mode must join distinct blocks from {sorted(allowed)} with '_' "
                         f"(e.g. 'field_force', 'torque'), got {mode!r}")
    return blocks


def vec3(x, name):
    v = np.asarray(x, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite (3,) vector, got {np.shape(x)}")
    return v


def rows3(x, name, n=None):
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{name} must have shape {want}, got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def block_weights(blocks, moment_norm, heading_weight, field_ref, torque_ref, force_ref, gradient_ref):
    w = []
    for b in blocks:
        if b == "bhat":
            w.append(heading_weight)
        elif b == "field":
            w.append(1.0 / field_ref)
        elif b == "torque":
            ref = torque_ref if torque_ref is not None else moment_norm * field_ref
            w.append(1.0 / ref)
        elif b == "force":
            ref = force_ref if force_ref is not None else moment_norm * gradient_ref
            w.append(1.0 / ref)
    return np.repeat(np.array(w, dtype=float), 3)


def positive(x, name, allow_none=False):
    if x is None and allow_none:
        return None
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number, got {x}")
    return float(x)
