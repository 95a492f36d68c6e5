"""The deformed FEM tissue in Meshcat, coloured by displacement (environment.model: deformable).

Drake's ``MeshcatVisualizer`` redraws a deformable body's surface at every publish (``SetObject``),
so the live view shows the deformation; but ``SetObject`` is not part of a Meshcat recording, and a
``replay.html`` would show the last mesh throughout.  :class:`TissueView` draws the tissue's
boundary surface itself, with per-vertex colours mapping the displacement magnitude |u| from
the reference mesh (:func:`displacement_colors`: the tissue colour at 0, blue at ``color_scale``
metres and beyond):

* live: one mesh at ``/magdrake/tissue/live``, redrawn every ``period`` s;
* recording (replay): a frozen snapshot ``/magdrake/tissue/NNNNN`` every ``period`` s, each shown
  in the animation from its time until the next one's (``visible`` keyframes), as the trail is.

:func:`add_visualization` removes the tissue's illustration role when it adds a TissueView, so the
two drawings do not overlap.
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import GeometryConfigurationVector
from pydrake.systems.framework import EventStatus, LeafSystem

from ...models.fem_mesh import surface_faces
from .options import ROOT

__all__ = ["TissueView", "displacement_colors", "TISSUE_RGB", "TISSUE_FULL_RGB"]

TISSUE_RGB = np.array([0.85, 0.45, 0.45])       # |u| = 0: the tissue colour
TISSUE_FULL_RGB = np.array([0.10, 0.30, 0.95])  # |u| >= color_scale


def displacement_colors(u: np.ndarray, color_scale: float) -> np.ndarray:
    """(N, 3) RGB in [0, 1]: linear from :data:`TISSUE_RGB` at |u| = 0 to :data:`TISSUE_FULL_RGB`
    at |u| >= ``color_scale`` (m)."""
    s = np.clip(np.linalg.norm(np.asarray(u, float).reshape(-1, 3), axis=1) / float(color_scale), 0.0, 1.0)
    return TISSUE_RGB[None, :] + s[:, None] * (TISSUE_FULL_RGB - TISSUE_RGB)[None, :]


class TissueView(LeafSystem):
    """Input ``configuration`` (the plant's ``deformable_body_configuration``: vertex positions, m,
    world); no outputs.  Draws ``tissue`` (a :class:`magdrake.plant.deformable_tissue.DeformableTissue`)
    every ``period`` s and at initialisation; ``recording``: freeze snapshots for the replay."""

    def __init__(self, meshcat, tissue, *, period: float, color_scale: float, recording: bool):
        super().__init__()
        if not (period > 0 and color_scale > 0):
            raise ValueError(f"TissueView: period and color_scale must be > 0, got {period}, {color_scale}")
        self.set_name("meshcat_tissue")
        self._meshcat = meshcat
        self._gid = tissue.geometry_id
        self._v0 = np.asarray(tissue.vertices, float)
        faces = surface_faces(np.asarray(tissue.tets, np.int64))
        self._used = np.unique(faces)                       # surface vertices, renumbered
        remap = np.full(len(self._v0), -1, np.int64)
        remap[self._used] = np.arange(len(self._used))
        self._faces = np.asfortranarray(remap[faces].T.astype(np.int32))
        self.color_scale = float(color_scale)
        self.recording = bool(recording)
        self._cfg = self.DeclareAbstractInputPort("configuration", AbstractValue.Make(GeometryConfigurationVector()))
        self.DeclareInitializationPublishEvent(self._on_init)
        self.DeclarePeriodicPublishEvent(float(period), 0.0, self._on_publish)
        self.DeclareForcedPublishEvent(self._on_publish)
        self.snapshots = 0
        self.max_displacement = 0.0

    def _on_init(self, context):
        self._meshcat.Delete(f"{ROOT}/tissue")
        self.snapshots = 0
        self._last = None
        self.max_displacement = 0.0
        return self._on_publish(context)

    def _on_publish(self, context):
        t = context.get_time()
        q = np.asarray(self._cfg.Eval(context).value(self._gid), float).reshape(-1, 3)
        u = q - self._v0
        self.max_displacement = max(self.max_displacement, float(np.linalg.norm(u, axis=1).max()))
        V = np.asfortranarray(q[self._used].T)
        C = np.asfortranarray(displacement_colors(u[self._used], self.color_scale).T)
        if not self.recording:
            self._meshcat.SetTriangleColorMesh(f"{ROOT}/tissue/live", V, self._faces, C)
            return EventStatus.Succeeded()
        if self._last is not None and self._last[0] >= t - 1e-12:   # a forced publish at the same time
            return EventStatus.Succeeded()
        path = f"{ROOT}/tissue/{self.snapshots:05d}"
        self._meshcat.SetTriangleColorMesh(path, V, self._faces, C)
        self._meshcat.SetProperty(path, "visible", False, 0.0)
        self._meshcat.SetProperty(path, "visible", True, t)
        if self._last is not None:
            self._meshcat.SetProperty(self._last[1], "visible", False, t)
        self._last = (t, path)
        self.snapshots += 1
        return EventStatus.Succeeded()
