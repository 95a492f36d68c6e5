"""TissueMonitor: displacement and strain of a FEM tissue patch (environment.model: deformable).

Input ``configuration`` (abstract GeometryConfigurationVector: the plant's
``deformable_body_configuration`` output, vertex positions in m, world).  Output ``tissue`` (4):
the largest vertex displacement from the reference mesh (m), the largest absolute principal
small strain over the tets (1), the largest vertex displacement along ``normal`` (m, + into the
wall: the indentation) and the number of elements.  Updated every ``period`` s (discrete state, so a reset
Simulator repeats it); :meth:`summary` gives the run's maxima for metrics.json.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import GeometryConfigurationVector
from pydrake.systems.framework import BasicVector, LeafSystem

from ..plant.deformable_tissue import max_principal_strain, reference_edge_inverses

__all__ = ["TissueMonitor", "TISSUE_COLUMNS"]

TISSUE_COLUMNS = ("tissue.max_displacement_m", "tissue.max_strain", "tissue.indentation_m", "tissue.elements")


class TissueMonitor(LeafSystem):
    def __init__(self, tissue, period: float, normal=(0.0, 0.0, 1.0)):
        super().__init__()
        self._gid = tissue.geometry_id
        self._v0 = np.asarray(tissue.vertices, float)
        self._t = np.asarray(tissue.tets, np.int64)
        self._d_inv = reference_edge_inverses(self._v0, self._t)
        self._n = np.asarray(normal, float) / np.linalg.norm(normal)
        self._ne = float(len(self._t))
        self._cfg = self.DeclareAbstractInputPort("configuration", AbstractValue.Make(GeometryConfigurationVector()))
        # [now: max |u|, max strain, indentation, elements; run maxima: the same three]
        self._state = self.DeclareDiscreteState(BasicVector(np.array([0, 0, 0, self._ne, 0, 0, 0], float)))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self.DeclareVectorOutputPort("tissue", 4, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).get_value()[:4]), prerequisites_of_calc={self.xd_ticket()})
        self.columns = list(TISSUE_COLUMNS)

    def _update(self, context, discrete_state):
        cfg = self._cfg.Eval(context)
        q = np.asarray(cfg.value(self._gid)).reshape(-1, 3)
        u = q - self._v0
        um = float(np.sqrt((u * u).sum(axis=1)).max())
        eps = float(max_principal_strain(self._v0, self._t, u, self._d_inv).max())
        ind = float(max(0.0, (u @ self._n).max()))
        x = discrete_state.get_mutable_vector().get_mutable_value()
        x[:] = [um, eps, ind, self._ne, max(x[4], um), max(x[5], eps), max(x[6], ind)]

    def summary(self, context) -> dict:
        x = context.get_discrete_state(self._state).get_value()
        return {"elements": int(self._ne), "vertices": int(len(self._v0)), "max_displacement_m": float(x[4]),
                "max_strain": float(x[5]), "max_indentation_m": float(x[6]),
                "final_max_displacement_m": float(x[0])}
