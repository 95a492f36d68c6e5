"""Current-driven field sources as Drake systems: the coil currents actually applied.

``ElectromagnetDrive`` and ``HelmholtzMaxwellDrive`` take the commanded coil currents and output
the currents the amplifiers deliver: each clipped to its coil's limit, with the clipping
reported as a "saturation" event (at most one per whole second of simulated time; the
allocation systems already respect the limits, an open-loop or user-supplied command may not).
The events are Context state (:mod:`magdrake.systems.events`): a per-step unrestricted update
checks the command the plant step uses; evaluating the output port never adds one.  Their ``source`` attribute is the field model
(``models.coil_set.CoilSetSource``) that ``MagneticWrench`` and the sensor arrays evaluate with these
currents.  Permanent magnets need no system: they are bound to plant bodies (arm flanges) or the
world in ``MagneticWrench`` directly.

Ports
-----
``ElectromagnetDrive``: input ``currents`` (n, A); output ``currents`` (n, A).
``HelmholtzMaxwellDrive``: the same with 6 currents (A: [hx, hy, hz, mx, my, mz], the Helmholtz
then the Maxwell pairs along x, y, z).
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from .events import EventWriter, declare_event_state


class _CurrentLimitedSource(LeafSystem):
    def __init__(self, source, events: bool = True):
        super().__init__()
        self.source = source
        self._limits = np.asarray(source.limits, float)
        self._neg_limits = -self._limits
        self._tol_limits = self._limits * (1 + 1e-12)
        if events:  # the saturation events (Context state), checked once per plant step
            declare_event_state(self)
            self.DeclarePerStepUnrestrictedUpdateEvent(self._check)

    def _command(self, context) -> np.ndarray:  # pragma: no cover - defined by the subclasses
        raise NotImplementedError

    def _check(self, context, state):
        u = self._command(context)
        over = np.abs(u) > self._tol_limits
        if over.any():
            t = context.get_time()
            names = [self.source.input_names[j] for j in np.flatnonzero(over)]
            worst = float(np.max(np.abs(u) / self._limits))
            EventWriter(self, context, state).add(
                t, "saturation", f"{self.source.name}: commanded currents beyond their limits for {names} "
                f"({worst:.3g}x the limit), clipped", once_key=f"clip:{self.source.name}:{int(t)}")

    def _limit(self, context, u):
        u = np.asarray(u, float)
        return np.minimum(np.maximum(u, self._neg_limits), self._limits)


class ElectromagnetDrive(_CurrentLimitedSource):
    def __init__(self, source, events: bool = True):
        n = source.n_inputs
        super().__init__(source, events)
        self._in = self.DeclareVectorInputPort("currents", n)
        self.DeclareVectorOutputPort("currents", n, lambda c, o: o.SetFromVector(self._limit(c, self._in.Eval(c))))

    def _command(self, context):
        return np.asarray(self._in.Eval(context), float)


class HelmholtzMaxwellDrive(ElectromagnetDrive):
    """The drive of a Helmholtz-Maxwell coil system: six currents [hx, hy, hz, mx, my, mz] (A)."""

    def __init__(self, source, events: bool = True):
        if source.n_inputs != 6:
            raise ValueError(f"HelmholtzMaxwellDrive needs a 6-input source, got {source.n_inputs}")
        super().__init__(source, events)
