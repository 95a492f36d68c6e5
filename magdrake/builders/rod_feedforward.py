"""The rod controller's path-derived inputs at build time: the coils' field authority check along
the path and the quasi-static feed-forward table (cached on disk, :mod:`magdrake.models.cache`).

Split out of :mod:`magdrake.builders.rods` (which imports them from here)."""
from __future__ import annotations

import numpy as np

__all__ = ["field_authority_shortfall", "field_authority_check", "statics_table"]


def field_authority_shortfall(src, path, bending_rigidity: float, moment: float, ds: float = 2e-3):
    """Where the path asks for more field than the coils can give: (s m, needed T, bound T) at the
    worst point, or None.  Needed: E I kappa(s) / |m|, the field normal to the tip magnet whose
    torque bends the tube to the path's curvature; bound: sum_j |B_j(p(s), I_max,j)|, the most
    field any currents within the limits can give (triangle inequality).  A necessary condition."""
    n = max(int(np.ceil(path.total_length / ds)), 2)
    s = np.linspace(ds, path.total_length - ds, n) if path.total_length > 2 * ds else np.array([0.5 * path.total_length])
    h = min(ds, 0.5 * float(s[0]))
    if h <= 0 or moment <= 0:
        return None
    kappa = np.linalg.norm(path.tangent_at_arclength(s + h) - path.tangent_at_arclength(s - h), axis=1) / (2 * h)
    need = bending_rigidity * kappa / moment
    bound = src.field_magnitude_bound(path.position_at_arclength(s))
    short = need - bound
    k = int(np.argmax(short))
    return (float(s[k]), float(need[k]), float(bound[k])) if short[k] > 0 else None


def field_authority_check(src, aname, path, bending_rigidity, moment, events):
    """An ``authority`` event at t = 0 if the coils cannot give the field the path's curvature needs."""
    worst = field_authority_shortfall(src, path, bending_rigidity, moment)
    if worst is not None:
        s, need, bound = worst
        events.add(0.0, "authority",
                   f"{aname}: at arc length {s:.3f} m of the path its curvature needs {1e3 * need:.1f} mT normal to "
                   f"the tip magnet (E I kappa / |m|), and the coils can give at most {1e3 * bound:.1f} mT there "
                   "whatever the currents (the sum of their field magnitudes at the limits): the tube cannot be "
                   "bent to the path", once_key=f"authority:{aname}")


def statics_table(rc, h, path, q_ref, dq: float = 2e-3):
    """Feed-forward table (q, F, tau, tip heading) of ``rod_control.feedforward: statics``: for
    insertions q from 0 to the path's end, the tip wrench that holds the free length q beyond the
    introducer's exit (a clamp along the entry axis) with the tip on the path at arc length
    q - q_ref, along its tangent, or, with statics_force_scale, the compromise's tip direction
    (``models.rod_statics.tip_wrench_table``)."""
    from ..models.rod_statics import tip_wrench_table

    if path is None:
        raise ValueError("rod_control.feedforward: 'statics' needs an autonomous path (rod_control.kind: autonomous)")
    if not rc.introducer_length > 0:
        raise ValueError("rod_control.feedforward: 'statics' needs rod_control.introducer_length > 0 (the clamp the "
                         "free length leaves from)")
    L = float(h.params.length)
    X = h.X_WEntry
    p0, t0 = X @ np.array([L, 0.0, 0.0]), X.rotation().matrix()[:, 0]
    q_end = float(path.total_length) + float(q_ref)
    if not q_end > dq:
        raise ValueError(f"rod_control.feedforward: 'statics': the path ends {q_end:.4g} m beyond the introducer exit")
    q = np.linspace(0.0, q_end, int(np.ceil(q_end / dq)) + 1)
    s = np.clip(q - q_ref, 0.0, path.total_length)
    weighted = dict(force_scale=rc.statics_force_scale, tol=1e-4) if rc.statics_force_scale > 0 else {}
    from ..models import rod_statics
    from ..models.cache import cached_arrays, source_stamp

    P, T, EI = path.position_at_arclength(s), path.tangent_at_arclength(s), float(h.params.bending_rigidity)
    # The table depends only on these inputs and the solver's code: cached on disk (magdrake.models.cache).
    import logging
    import time

    clock, st = time.perf_counter(), {}
    got = cached_arrays("rod_statics", [source_stamp(rod_statics), p0, t0, P, T, q, EI, weighted],
                        lambda: dict(zip(("F", "tau", "ok", "heading"),
                                         tip_wrench_table(p0, t0, P, T, q, EI, with_tangents=True, **weighted))),
                        stats=st)
    logging.getLogger("magdrake.build").info("%s: statics feed-forward table (%d insertions) %s in %.2f s",
                                             getattr(h, "name", "rod"), len(q),
                                             "read from the cache" if st["hit"] else "solved", time.perf_counter() - clock)
    F, tau, ok, heading = got["F"], got["tau"], got["ok"].astype(bool), got["heading"]
    if not np.all(ok):
        import warnings

        warnings.warn(f"rod_control.feedforward 'statics': no exact rod shape for {int(np.sum(~ok))} of {len(q)} "
                      "insertions (the nearest is used)", stacklevel=2)
    return q, F, tau, heading
