"""The anatomy data model: surfaces, tissue volume, centerline branches, targets and entry points
(all lengths m, in the anatomy's local frame)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Branch", "Target", "EntryPoint", "Anatomy"]


@dataclass
class Branch:
    """Centerline branch: ``points`` (N,3) m, ``radii`` (N,) m; ``parent`` id (-1 root),
    ``parent_index`` = index of the parent point where it starts, ``children`` ids."""

    id: int
    name: str
    parent: int
    parent_index: int
    generation: int
    points: np.ndarray
    radii: np.ndarray
    children: tuple[int, ...] = ()


@dataclass
class Target:
    """Named target inside the lumen: position (3,) m on branch ``branch_id``.
    ``deflection_deg``: angle between the branch direction and the main entry axis
    (bronchial tree), else None."""

    name: str
    position: np.ndarray
    branch_id: int
    deflection_deg: float | None = None


@dataclass
class EntryPoint:
    """Insertion pose: position (3,) m at an opening and unit inward ``direction``."""

    name: str
    position: np.ndarray
    direction: np.ndarray
    branch_id: int


@dataclass
class Anatomy:
    """A generated anatomy (all lengths m, local frame documented per params class).

    wall_*   closed watertight boundary of the tissue solid (outward normals);
    lumen_*  inner lumen surface with openings (normals into the lumen);
    tet_*    tetrahedral tissue volume (positive det[v1-v0, v2-v0, v3-v0]).
    """

    name: str
    params: dict
    wall_vertices: np.ndarray
    wall_faces: np.ndarray
    lumen_vertices: np.ndarray
    lumen_faces: np.ndarray
    tet_vertices: np.ndarray
    tets: np.ndarray
    branches: list[Branch]
    targets: dict[str, Target]
    entry_points: dict[str, EntryPoint]
    info: dict = field(default_factory=dict)

    def centerline_table(self) -> np.ndarray:
        """(N,5) array x, y, z, radius (m), branch_id."""
        rows = [np.column_stack([b.points, b.radii, np.full(len(b.radii), b.id)]) for b in self.branches]
        return np.vstack(rows)

    def wall_mesh(self):
        """Wall surface as a trimesh.Trimesh."""
        import trimesh

        return trimesh.Trimesh(self.wall_vertices, self.wall_faces, process=False)

    def lumen_mesh(self):
        """Lumen surface as a trimesh.Trimesh (open, normals into the lumen)."""
        import trimesh

        return trimesh.Trimesh(self.lumen_vertices, self.lumen_faces, process=False)
