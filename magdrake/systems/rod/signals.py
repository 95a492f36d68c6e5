"""``RodSignals``: the per-rod logged signals (tip pose, field, deviation, bending, command)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from .directions import angle_deg
from .ports import COMMAND_SIZE, TIP_STATE_SIZE
from .tip_state import TipGeometry

__all__ = ["RodSignalSpec", "RodSignals"]


@dataclass
class RodSignalSpec:
    """One rod's logging: name, handle, index of its controlled magnet in the wrench (or None),
    bending reference direction, and whether desired-heading / command inputs are connected."""

    name: str
    handle: object
    magnet_index: int | None
    reference: np.ndarray
    controlled: bool = False
    insertion_mode: str = "velocity"
    magnet: object = None  # MagnetAttachment whose true pose is logged (a tracked rod), or None
    # read the rod's tip state from an input ``tip_state_<name>`` (a RodTipState of the same
    # magnet, or of any magnet when ``magnet`` is None: only its first 7 entries are used then)
    # instead of recomputing it from the plant's body poses
    tip_port: bool = False


class RodSignals(LeafSystem):
    """Per-rod logged signals (all world frame, SI units in the column names).

    Per rod ``<n>``: tip position ``<n>.tip_{x,y,z}_m``, tip heading ``<n>.tip_heading_{x,y,z}``,
    desired heading ``<n>.desired_heading_{x,y,z}`` (NaN when not controlled), field magnitude at
    the tip magnet ``<n>.tip_field_T``, deviation angle between the field and the tip heading
    ``<n>.deviation_deg``, bending angle between the tip heading and the reference direction
    ``<n>.bending_deg``, insertion coordinate ``<n>.insertion_m``; for the controlled rod also
    the command ``<n>.cmd_insertion_m_per_s`` (or ``_m``) and ``<n>.cmd_dir_{x,y,z}``; for a
    tracked rod (spec ``magnet``) the true pose of that magnet ``<n>.magnet_{x,y,z}_m`` and its
    moment direction ``<n>.magnet_dir_{x,y,z}`` (the reference of the tracking errors).
    Inputs: ``body_poses``, ``magnet_field`` (3M, the wrench's), and per controlled rod
    ``desired_heading_<n>`` (3) and ``command_<n>`` (4); per rod with ``tip_port`` its tip state
    ``tip_state_<n>`` (13), which then replaces the body poses for that rod (``body_poses`` is
    evaluated only when some rod has no such input).
    """

    def __init__(self, specs: Sequence[RodSignalSpec], n_magnets: int):
        super().__init__()
        self._specs = list(specs)
        self._tips = [TipGeometry(sp.handle, sp.magnet) for sp in self._specs]
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._field = self.DeclareVectorInputPort("magnet_field", 3 * n_magnets)
        self._desired, self._command, self._tip_in = {}, {}, {}
        self._need_poses = any(not sp.tip_port for sp in self._specs)
        cols = []
        for sp in self._specs:
            n = sp.name
            cols += [f"{n}.tip_{c}_m" for c in "xyz"] + [f"{n}.tip_heading_{c}" for c in "xyz"]
            cols += [f"{n}.desired_heading_{c}" for c in "xyz"]
            cols += [f"{n}.tip_field_T", f"{n}.deviation_deg", f"{n}.bending_deg", f"{n}.insertion_m"]
            if sp.magnet is not None:
                cols += [f"{n}.magnet_{c}_m" for c in "xyz"] + [f"{n}.magnet_dir_{c}" for c in "xyz"]
            if sp.tip_port:
                self._tip_in[n] = self.DeclareVectorInputPort(f"tip_state_{n}", TIP_STATE_SIZE)
            if sp.controlled:
                self._desired[n] = self.DeclareVectorInputPort(f"desired_heading_{n}", 3)
                self._command[n] = self.DeclareVectorInputPort(f"command_{n}", COMMAND_SIZE)
                unit = "m_per_s" if sp.insertion_mode == "velocity" else "m"
                cols += [f"{n}.cmd_insertion_{unit}"] + [f"{n}.cmd_dir_{c}" for c in "xyz"]
        self.columns = cols
        self.DeclareVectorOutputPort("signals", len(cols), self._calc)

    def _calc(self, context, output):
        poses = self._poses.Eval(context) if self._need_poses else None
        B_all = np.asarray(self._field.Eval(context)).reshape(-1, 3)
        out = []
        for sp, tip in zip(self._specs, self._tips):
            x = self._tip_in[sp.name].Eval(context) if sp.tip_port else tip.state(poses)
            p, h, q = x[0:3], x[3:6], x[6]
            d = self._desired[sp.name].Eval(context) if sp.controlled else np.full(3, np.nan)
            if sp.magnet_index is not None:
                B = B_all[sp.magnet_index]
                nb = float(np.linalg.norm(B))
                dev = float(angle_deg(h, B)[0]) if nb > 0 else math.nan
            else:
                nb, dev = math.nan, math.nan
            bend = float(angle_deg(h, sp.reference)[0])
            out += [*p, *h, *d, nb, dev, bend, q]
            if sp.magnet is not None:
                out += [*x[7:10], *(x[10:13] / np.linalg.norm(x[10:13]))]
            if sp.controlled:
                out += list(self._command[sp.name].Eval(context))
        output.SetFromVector(np.asarray(out, float))
