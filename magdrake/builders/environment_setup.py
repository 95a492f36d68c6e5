"""What the environment builders added to the plant before Finalize: the anatomy, its pose, its
contact model and its sheaths (:func:`magdrake.builders.anatomy.add_environment_anatomy`,
:func:`magdrake.builders.deformable.add_deformable_environment`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..models.anatomy.data_model import Anatomy

__all__ = ["EnvironmentSetup"]


@dataclass
class EnvironmentSetup:
    """What the environment builder added (before Finalize); the runner calls
    :meth:`lock_sheaths` once with the initial state and :meth:`between_chunks` between chunks."""

    anatomy: Anatomy
    X_WA: object
    contact: object
    method: str
    body: object = None
    geometry_ids: list = field(default_factory=list)
    sheaths: list = field(default_factory=list)
    max_chunk: float = float("inf")
    tissue: object = None             # FEM tissue (environment.model: deformable): a DeformableTissue
    tissue_monitor: object = None     # its TissueMonitor, added with the contact monitor

    def lock_sheaths(self, plant_context) -> int:
        """Lock the rod joints behind the entry plane (once, with the initial state set)."""
        return sum(sh.lock_all(plant_context) for sh in self.sheaths)

    def between_chunks(self, plant_context) -> int:
        """Unlock the rod joints that came within a segment of the entry plane."""
        return sum(sh.update(plant_context) for sh in self.sheaths)
