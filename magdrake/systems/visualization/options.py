"""What the Meshcat view draws: :class:`VisualizationOptions`, :class:`FieldGrid`, the colours and
the root path ``/magdrake`` of the overlay in the Meshcat tree."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pydrake.geometry import Rgba

ROOT = "/magdrake"
# Overlay colours are opaque: a translucent object behind the translucent anatomy would fail three.js's
# depth test (transparent materials write depth and are sorted by object origin) and vanish.
COIL_RGBA = Rgba(0.72, 0.45, 0.20, 1.0)
PATH_RGBA = Rgba(0.1, 0.7, 0.2, 1.0)
TRAIL_RGBA = Rgba(0.85, 0.1, 0.1, 1.0)
FORCE_RGBA = Rgba(0.9, 0.15, 0.1, 1.0)
TORQUE_RGBA = Rgba(0.15, 0.3, 0.95, 1.0)
DESIRED_RGBA = Rgba(0.1, 0.75, 0.2, 1.0)
FIELD_RGBA = Rgba(0.55, 0.2, 0.75, 1.0)
CONTACT_RGBA = Rgba(0.95, 0.75, 0.0, 1.0)
SENSOR_RGBA = Rgba(0.1, 0.5, 0.9, 1.0)
ESTIMATE_RGBA = Rgba(0.0, 0.8, 0.9, 1.0)


# ---------------------------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------------------------
@dataclass
class FieldGrid:
    """Field arrows on a ``counts`` grid filling a box of ``size`` (m) centred at ``center`` (m, world).

    Arrow length = min(|B| * scale, max_length); ``scale`` in m/T (None: 0.8 * spacing / median
    |B| of the first evaluation), ``max_length`` in m (None: 0.9 * smallest grid spacing).
    ``period``: update period (s); the field changes only as fast as the actuators move.
    """

    center: Sequence[float] = (0.0, 0.0, 0.0)
    size: Sequence[float] = (0.2, 0.2, 0.1)
    counts: Sequence[int] = (5, 5, 3)
    period: float = 0.2
    scale: Optional[float] = None
    max_length: Optional[float] = None

    def __post_init__(self):
        self.center = np.asarray(self.center, float).reshape(3)
        self.size = np.asarray(self.size, float).reshape(3)
        self.counts = np.asarray(self.counts, int).reshape(3)
        if np.any(self.size < 0) or not np.all(np.isfinite(self.size)):
            raise ValueError(f"FieldGrid.size: expected three lengths >= 0 (m), got {self.size.tolist()}")
        if np.any(self.counts < 1) or int(np.prod(self.counts)) > 2000:
            raise ValueError(f"FieldGrid.counts: expected three counts >= 1 with a product <= 2000, "
                             f"got {self.counts.tolist()}")
        if not self.period > 0:
            raise ValueError(f"FieldGrid.period: expected > 0 (s), got {self.period}")


@dataclass
class VisualizationOptions:
    """What :func:`add_visualization` draws and records (SI units).

    publish_period: s between geometry/arrow updates (also the replay keyframe period).
    contact_forces / proximity: Drake's ContactVisualizer / hidden proximity geometry.
    anatomy_alpha: opacity given to the anatomy (world-body visual geometry) when it is more opaque.
    force_scale, torque_scale: arrow metres per N / per N*m (None: L_ref / f_ref and L_ref / tau_ref
      with L_ref = 3 capsule lengths, f_ref = the heaviest capsule's weight, tau_ref = |m| B_ref).
    arrow_clip: longest arrow as a multiple of L_ref.
    trail_period: s between trail points; trail_chunk: points per replayed trail segment.
    readouts / readout_period: slider read-outs and their update period (s); live only.
    field_grid: a :class:`FieldGrid` or None (off).
    tissue_period: s between redraws of a FEM tissue (environment.model: deformable; each one a
      frozen snapshot in the replay); tissue_color_scale: the displacement magnitude (m) drawn in
      full blue (the tissue colour at 0, linear in between; :mod:`.tissue_view`).
    replay: record for :meth:`MeshcatVisualization.save_replay` (None: scenario.outputs.replay).
    replay_fps: recording frame rate.  camera: "robots" (frame the robots and their workspace: the
      desired paths, a rod's reach; a sphere of at least 3 capsule lengths), "scene" (the actuators too),
      "workspace" (the paths and robots, no minimum size) or None (Meshcat's default view).
    illustration / illustration_color, proximity_color / proximity_alpha, alpha_sliders,
      delete_on_initialization_event: the ``MeshcatVisualizerParams`` of the geometry.
    :meth:`from_config` maps the scenario's ``visualization`` (Drake's ``VisualizationConfig``).
    """

    publish_period: float = 1.0 / 30.0
    contact_forces: bool = True
    proximity: bool = False
    anatomy_alpha: float = 0.3
    force_scale: Optional[float] = None
    torque_scale: Optional[float] = None
    arrow_clip: float = 3.0
    trail_period: float = 0.05
    trail_chunk: int = 10
    readouts: bool = True
    readout_period: float = 0.25
    field_grid: Optional[FieldGrid] = None
    tissue_period: float = 0.1
    tissue_color_scale: float = 5.0e-5
    replay: Optional[bool] = None
    replay_fps: float = 30.0
    camera: Optional[str] = "robots"
    illustration: bool = True
    illustration_color: Rgba = field(default_factory=lambda: Rgba(0.9, 0.9, 0.9, 1.0))
    proximity_color: Rgba = field(default_factory=lambda: Rgba(0.8, 0.5, 0.2, 0.4))
    proximity_alpha: float = 0.5
    alpha_sliders: bool = False
    delete_on_initialization_event: bool = True

    @classmethod
    def from_config(cls, config, **overrides) -> "VisualizationOptions":
        """Options from Drake's ``VisualizationConfig`` (the scenario's ``visualization``), mapped as
        Drake's ``ApplyVisualizationConfig`` maps it onto ``MeshcatVisualizerParams``: publish_period,
        publish_illustration / default_illustration_color, publish_proximity / default_proximity_color
        / initial_proximity_alpha, publish_contacts, enable_alpha_sliders,
        delete_on_initialization_event.  (``ApplyVisualizationConfig`` itself is not used: it also
        adds LCM publishers, and its contact arrows have Drake's 1 N per metre scale, too small for
        gram-scale robots.)  ``lcm_bus``, ``publish_inertia`` and ``enable_meshcat_creation`` are
        not used."""
        values = dict(publish_period=float(config.publish_period), illustration=bool(config.publish_illustration),
                      illustration_color=config.default_illustration_color,
                      proximity=bool(config.publish_proximity), proximity_color=config.default_proximity_color,
                      proximity_alpha=float(config.initial_proximity_alpha),
                      contact_forces=bool(config.publish_contacts), alpha_sliders=bool(config.enable_alpha_sliders),
                      delete_on_initialization_event=bool(config.delete_on_initialization_event))
        values.update(overrides)
        return cls(**values)

    def __post_init__(self):
        for name in ("publish_period", "trail_period", "readout_period", "replay_fps", "arrow_clip", "tissue_period",
                     "tissue_color_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VisualizationOptions.{name}: expected a positive number, got {v!r}")
        if not 0.0 <= self.anatomy_alpha <= 1.0:
            raise ValueError(f"VisualizationOptions.anatomy_alpha: expected 0..1, got {self.anatomy_alpha}")
        if int(self.trail_chunk) < 2:
            raise ValueError(f"VisualizationOptions.trail_chunk: expected >= 2 points, got {self.trail_chunk}")
        if self.camera not in (None, "robots", "scene", "workspace"):
            raise ValueError(f"VisualizationOptions.camera: expected 'robots', 'scene', 'workspace' or None, "
                             f"got {self.camera!r}")
        for name in ("force_scale", "torque_scale"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"VisualizationOptions.{name}: expected None or > 0, got {v!r}")
