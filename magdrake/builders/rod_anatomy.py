"""The anatomy a rod works in: which one and where (``rod_control.anatomy`` or the environment's),
its targets in world coordinates, and the centerline path to a target (builders layer)."""
from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from .. import scenario as sc
from ..plant.capsule import pose_to_transform

__all__ = ["geometry_anatomy", "anatomy_targets", "centerline_to_target"]


def geometry_anatomy(scenario: sc.Scenario):
    """(Anatomy, X_WA) used for targets, entry and paths, or (None, None).

    ``rod_control.anatomy`` posed by ``rod_control.anatomy_position/_rpy_deg``, else a bundled
    ``environment.anatomy`` posed by ``environment.pose``.
    """
    from ..models.anatomy.anatomy_files import load_bundled_anatomy
    from ..models.anatomy.params import ANATOMY_NAMES

    rc = scenario.rod_control
    if rc.anatomy:
        if rc.anatomy not in ANATOMY_NAMES:
            raise ValueError(f"rod_control.anatomy: '{rc.anatomy}' is not a bundled anatomy "
                             f"({', '.join(ANATOMY_NAMES)})")
        pose = sc.Pose(position=list(rc.anatomy_position), rpy_deg=list(rc.anatomy_rpy_deg))
        return load_bundled_anatomy(rc.anatomy), pose_to_transform(pose)
    if scenario.environment.anatomy in ANATOMY_NAMES:
        return load_bundled_anatomy(scenario.environment.anatomy), pose_to_transform(scenario.environment.pose)
    return None, None


def anatomy_targets(anatomy, X_WA: RigidTransform, names=()) -> dict:
    """Target name -> (world position, required deflection in deg or None), in ``names`` order."""
    names = list(names) or sorted(anatomy.targets)
    out = {}
    for n in names:
        if n not in anatomy.targets:
            raise ValueError(f"rod_control.targets: '{n}' is not a target of {anatomy.name} "
                             f"({', '.join(sorted(anatomy.targets))})")
        t = anatomy.targets[n]
        out[n] = (X_WA @ np.asarray(t.position, float), t.deflection_deg)
    return out


def centerline_to_target(anatomy, target: str, X_WA: RigidTransform) -> np.ndarray:
    """World points of the centerline from the root entry through the branch chain to ``target``.

    Branches start at their parent's point ``parent_index``; the chain is cut at the centerline
    point nearest the target (or the one before it when the nearest lies beyond the target) and
    the target is appended.
    """
    if target not in anatomy.targets:
        raise ValueError(f"rod_control.path_target: '{target}' is not a target of {anatomy.name} "
                         f"({', '.join(sorted(anatomy.targets))})")
    t = anatomy.targets[target]
    by_id = {b.id: b for b in anatomy.branches}
    chain, b = [], by_id[t.branch_id]
    while True:
        chain.append(b)
        if b.parent < 0:
            break
        b = by_id[b.parent]
    chain.reverse()
    pts = []
    for i, b in enumerate(chain):
        stop = chain[i + 1].parent_index + 1 if i + 1 < len(chain) else len(b.points)
        seg = np.asarray(b.points[:stop], float)
        pts.append(seg if not pts else seg[1:] if np.allclose(seg[0], pts[-1][-1]) else seg)
    P = np.vstack(pts)
    k = int(np.argmin(np.linalg.norm(P - t.position, axis=1)))
    if k > 0 and (P[k] - P[k - 1]) @ (t.position - P[k]) < 0:
        k -= 1  # the nearest point lies beyond the target: stop before it (no backward step)
    P = np.vstack([P[:k + 1], t.position])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-9])
    return np.array([X_WA @ p for p in P[keep]])
