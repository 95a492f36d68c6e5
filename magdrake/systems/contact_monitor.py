"""Robot-anatomy contact monitor: forces, contact count, penetration, contact episodes.

``ContactMonitor`` reads the plant's ``contact_results`` once per plant step (a periodic discrete
update at the plant's time step: the contact results are those of the step just taken, cached by
the plant, so no contact query is repeated) and keeps, per robot:

* ``normal_N`` / ``friction_N``: magnitudes of the wall force components along and across the
  contact normal, summed over the robot's contacts with the anatomy; ``tip_normal_N`` /
  ``tip_friction_N``: the same for the robot's tip body (robots with a tip only: a continuum
  robot; a capsule is one body, so it has neither these columns nor ``max_tip_contact_force_N``);
* ``contacts``: number of contact pairs (point pairs or hydroelastic surfaces) robot-anatomy;
* ``penetration_m``: deepest penetration: the point-pair depth, or for a hydroelastic surface
  p_max / |grad p| of the compliant field (exact for Drake's piecewise-linear pressure field on
  the element where the maximum occurs), p_max sampled at the surface's vertices.

and the run aggregates for ``metrics.json`` (:meth:`ContactMonitor.summary`): the largest total
wall force, its mean over the steps in contact, contact time, the number of contact episodes
(runs of consecutive steps in contact: a "collision" in the paper's sense), the first contact
time and the deepest penetration.

Normal of a hydroelastic contact: the area-weighted mean face normal of (a sample of at most
``max_faces`` = 8 faces of) the contact surface; the friction part is the rest of the force.
The pressure maximum is sampled at up to ``max_vertices`` = 16 evenly spaced vertices (a few
hundred pybind calls per step would cost as much as the magnetic wrench).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["ContactMonitor", "MonitoredRobot", "COLUMNS"]

#: per-robot output columns (suffixes), SI units, of a robot with a tip body.
COLUMNS = ("contact_normal_N", "contact_friction_N", "tip_contact_normal_N", "tip_contact_friction_N",
           "contact_count", "max_penetration_m")
#: the same for a robot without a tip (a capsule: its tip would be the whole body).
COLUMNS_NO_TIP = tuple(c for c in COLUMNS if not c.startswith("tip_"))
_AGG = ("max_force", "force_sum", "steps_in_contact", "episodes", "first_contact", "in_contact", "max_penetration",
        "max_tip_force")


class MonitoredRobot:
    """A robot's name, its collision geometry ids and those of its tip body (``None``: a robot
    without a tip, such as a capsule: no ``tip_*`` columns and no tip metric)."""

    def __init__(self, name: str, geometry_ids, tip_geometry_ids=None):
        self.name = name
        self.geometry_ids = [int(g.get_value()) if hasattr(g, "get_value") else int(g) for g in geometry_ids]
        self.has_tip = tip_geometry_ids is not None
        self.tip_ids = {int(g.get_value()) if hasattr(g, "get_value") else int(g) for g in (tip_geometry_ids or ())}
        self.columns = COLUMNS if self.has_tip else COLUMNS_NO_TIP


def _gid(g) -> int:
    return int(g.get_value())


class ContactMonitor(LeafSystem):
    """Per-robot wall contact of the anatomy (module docstring).

    Input ``contact_results`` (abstract ContactResults of the plant).  Output ``contact``
    (per robot :data:`COLUMNS`, or :data:`COLUMNS_NO_TIP` for a robot without a tip; N / count /
    m; names in ``columns``) holding the values of the last plant step; before the first update
    (the t = 0 row of a log) it is evaluated from the input, the contact results the plant
    reports then (with sampled output ports, Drake's default, none before the first step).
    """

    def __init__(self, robots: list[MonitoredRobot], wall_geometry_ids, time_step: float, *, max_faces: int = 8,
                 max_vertices: int = 16):
        super().__init__()
        self.robots = list(robots)
        self._wall = {int(g.get_value()) if hasattr(g, "get_value") else int(g) for g in wall_geometry_ids}
        self._owner = {}
        for k, r in enumerate(self.robots):
            for g in r.geometry_ids:
                self._owner[g] = (k, g in r.tip_ids)
        self._max_faces, self._max_vertices = int(max_faces), int(max_vertices)
        n = len(self.robots)
        self.n_now, self.n_agg = 6 * n, len(_AGG) * n
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        x0 = np.zeros(self.n_now + self.n_agg)
        for k in range(n):
            x0[self.n_now + len(_AGG) * k + _AGG.index("first_contact")] = np.nan
        self._state = self.DeclareDiscreteState(BasicVector(x0))
        self.DeclarePeriodicDiscreteUpdateEvent(float(time_step), 0.0, self._update)
        self.DeclareStateOutputPort("state", self._state)
        # indices into the 6-per-robot "now" block of the columns each robot has
        self._out_idx = np.array([6 * k + COLUMNS.index(c) for k, r in enumerate(self.robots) for c in r.columns], int)
        self.DeclareVectorOutputPort("contact", len(self._out_idx), self._calc_contact,
                                     prerequisites_of_calc={self.xd_ticket(), self._results.ticket()})
        self.columns = [f"{r.name}.{c}" for r in self.robots for c in r.columns]

    # -- contact evaluation ---------------------------------------------------------------------
    # Everything below runs once per plant step, so it works on Python floats (one pybind call per
    # quantity read, no small numpy arrays); the arithmetic is that of the formulas above.
    def _hydro(self, info):
        """(F_Ac_W (3,) N, normal part N, friction part N, penetration m, id_M, id_N) of one
        hydroelastic contact."""
        s = info.contact_surface()
        fn, ft, depth = self._hydro_parts(info, s)
        return np.asarray(info.F_Ac_W().translational()), fn, ft, depth, _gid(s.id_M()), _gid(s.id_N())

    def _hydro_parts(self, info, s):
        """(|F.n|, |F - (F.n) n|, p_max / |grad p|) of the hydroelastic contact ``info`` with
        surface ``s``: n the unit area-weighted mean normal of the sampled faces, p_max the
        largest pressure at the sampled vertices, grad p the compliant field's gradient."""
        Fx, Fy, Fz = info.F_Ac_W().translational().tolist()
        tri = s.is_triangle()
        mesh = s.tri_mesh_W() if tri else s.poly_mesh_W()
        nf = mesh.num_faces()
        area, normal = mesh.area, mesh.face_normal
        nx = ny = nz = 0.0
        for f in range(0, nf, max(1, nf // self._max_faces)):
            a = area(f)
            u0, u1, u2 = normal(f).tolist()
            nx += a * u0
            ny += a * u1
            nz += a * u2
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if nn > 0:
            nx, ny, nz = nx / nn, ny / nn, nz / nn
        else:
            nx = ny = nz = 0.0
        Fn = Fx * nx + Fy * ny + Fz * nz
        fn = abs(Fn)
        ft = math.sqrt((Fx - Fn * nx) ** 2 + (Fy - Fn * ny) ** 2 + (Fz - Fn * nz) ** 2)
        nv = mesh.num_vertices()
        field = s.tri_e_MN() if tri else s.poly_e_MN()
        p_max = max(map(field.EvaluateAtVertex, range(0, nv, max(1, nv // self._max_vertices))), default=0.0)
        depth = 0.0
        grad = None
        if s.HasGradE_M():
            grad = s.EvaluateGradE_M_W(0)
        elif s.HasGradE_N():
            grad = s.EvaluateGradE_N_W(0)
        if grad is not None:
            g0, g1, g2 = grad.tolist()
            gn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
            if gn > 0:
                depth = float(p_max / gn)
        return fn, ft, depth

    def _deformable_parts(self, info):
        """(|F.n|, |F - (F.n) n|) of one deformable contact: n the area-weighted mean normal of
        its contact mesh.  The penetration is not reported: the FEM tissue deforms instead
        (its displacement is the tissue monitor's)."""
        Fx, Fy, Fz = info.F_Ac_W().translational().tolist()
        mesh = info.contact_mesh()
        nx = ny = nz = 0.0
        nf = mesh.num_faces()
        for f in range(0, nf, max(1, nf // self._max_faces)):
            a = mesh.area(f)
            u0, u1, u2 = mesh.face_normal(f).tolist()
            nx, ny, nz = nx + a * u0, ny + a * u1, nz + a * u2
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = (nx / nn, ny / nn, nz / nn) if nn > 0 else (0.0, 0.0, 0.0)
        Fn = Fx * nx + Fy * ny + Fz * nz
        return abs(Fn), math.sqrt((Fx - Fn * nx) ** 2 + (Fy - Fn * ny) ** 2 + (Fz - Fn * nz) ** 2)

    def _calc_contact(self, context, output):
        # Before the first update (t = 0: the state still holds its zeros) the values of the
        # contact results at hand, which that update will store.
        if context.get_time() == 0.0:
            now = np.asarray([v for r in self._now(context) for v in r], float)
        else:
            now = context.get_discrete_state(self._state).get_value()[:self.n_now]
        output.SetFromVector(now[self._out_idx])

    def _now(self, context) -> list:
        """Per robot the 6 :data:`COLUMNS` values of the contact results in ``context``."""
        n = len(self.robots)
        res = self._results.Eval(context)
        n_pp, n_hy = res.num_point_pair_contacts(), res.num_hydroelastic_contacts()
        now = [[0.0] * 6 for _ in range(n)]
        n_df = res.num_deformable_contacts()  # FEM tissue (environment.model: deformable)
        for i in range(n_df):
            info = res.deformable_contact_info(i)
            a, b = _gid(info.id_A()), _gid(info.id_B())  # A: the deformable tissue
            if b not in self._owner or a not in self._wall:
                continue
            k, tip = self._owner[b]
            fn, ft = self._deformable_parts(info)
            self._add(now[k], tip, fn, ft, 0.0)
        if n_pp or n_hy:
            owner, wall = self._owner, self._wall
            for i in range(n_pp):
                info = res.point_pair_contact_info(i)
                pp = info.point_pair()
                a, b = _gid(pp.id_A), _gid(pp.id_B)
                robot_g = a if a in owner and b in wall else b if b in owner and a in wall else None
                if robot_g is None:
                    continue
                k, tip = owner[robot_g]
                fx, fy, fz = info.contact_force().tolist()
                h0, h1, h2 = pp.nhat_BA_W.tolist()
                fh = fx * h0 + fy * h1 + fz * h2
                fn = abs(fh)
                ft = math.sqrt((fx - fh * h0) ** 2 + (fy - fh * h1) ** 2 + (fz - fh * h2) ** 2)
                self._add(now[k], tip, fn, ft, float(pp.depth))
            for i in range(n_hy):
                info = res.hydroelastic_contact_info(i)
                s = info.contact_surface()
                a, b = _gid(s.id_M()), _gid(s.id_N())
                robot_g = a if a in owner and b in wall else b if b in owner and a in wall else None
                if robot_g is None:
                    continue
                k, tip = owner[robot_g]
                fn, ft, depth = self._hydro_parts(info, s)
                self._add(now[k], tip, fn, ft, depth)
        return now

    def _update(self, context, discrete_state):
        vec = discrete_state.get_mutable_vector()
        x = vec.get_mutable_value()
        n = len(self.robots)
        now = self._now(context)
        t = context.get_time()
        L = len(_AGG)
        agg = x[self.n_now:].tolist()
        for k in range(n):
            r = now[k]
            total = math.hypot(r[0], r[1])
            on = r[4] > 0
            a = agg[L * k:L * k + L]
            a[0] = max(a[0], total)
            a[7] = max(a[7], math.hypot(r[2], r[3]))
            if on:
                a[1] += total
                a[2] += 1
                if not a[5]:
                    a[3] += 1
                if math.isnan(a[4]):
                    a[4] = t
            a[5] = 1.0 if on else 0.0
            a[6] = max(a[6], r[5])
            agg[L * k:L * k + L] = a
        x[:] = [v for r in now for v in r] + agg

    @staticmethod
    def _add(row, tip, fn, ft, depth):
        row[0] += fn
        row[1] += ft
        if tip:
            row[2] += fn
            row[3] += ft
        row[4] += 1
        row[5] = max(row[5], depth)

    # -- metrics --------------------------------------------------------------------------------
    def summary(self, context, time_step: float) -> dict:
        """{robot: contact metrics} from the monitor's state in ``context`` (its own context)."""
        x = context.get_discrete_state(self._state).get_value()
        agg = x[self.n_now:].reshape(len(self.robots), len(_AGG))
        out = {}
        for r, a in zip(self.robots, agg):
            steps = int(a[2])
            out[r.name] = {
                "max_contact_force_N": float(a[0]),
                "mean_contact_force_N": float(a[1] / steps) if steps else 0.0,
                **({"max_tip_contact_force_N": float(a[7])} if r.has_tip else {}),
                "contact_time_s": steps * float(time_step),
                "collision_count": int(a[3]),
                "first_contact_time_s": None if np.isnan(a[4]) else float(a[4]),
                "max_penetration_m": float(a[6]),
            }
        return out
