"""Geometry of the overlay, free of any system: arrow lengths, coil tori, grids, sampled paths, and
:class:`MeshcatArrow` (a shaft and a head animated with ``time_in_recording``)."""
from __future__ import annotations

import numpy as np
from pydrake.geometry import Cylinder, MeshcatCone, Rgba
from pydrake.math import RigidTransform, RotationMatrix

def arrow_length(magnitude, scale: float, max_length: float) -> np.ndarray:
    """Linear, clipped arrow length: L = min(|v| * scale, max_length) (m); non-finite -> 0."""
    m = np.asarray(magnitude, float)
    out = np.clip(m * scale, 0.0, max_length)
    return np.where(np.isfinite(out), out, 0.0)


def torus_mesh(center, axis, radius: float, tube_radius: float, axial_half_length: float | None = None,
               n_major: int = 48, n_minor: int = 10):
    """Triangle mesh of a torus around ``axis`` through ``center`` (a coil winding of mean ``radius``).

    Vertex (theta, phi) = c + (R + a cos phi) e_r(theta) + h sin phi n, with a = tube_radius
    (radial half-thickness) and h = axial_half_length (default a: a circular tube; a winding of
    axial length l has h = l / 2). Returns vertices (3, n_major * n_minor) and int32 faces (3, 2 n).
    """
    c = np.asarray(center, float).reshape(3)
    n = np.asarray(axis, float).reshape(3)
    if not np.linalg.norm(n) > 0:
        raise ValueError(f"torus_mesh axis: must be non-zero, got {n.tolist()}")
    if not (radius > 0 and tube_radius > 0):
        raise ValueError(f"torus_mesh: radius and tube_radius must be > 0 (m), got {radius}, {tube_radius}")
    n = n / np.linalg.norm(n)
    h = tube_radius if axial_half_length is None else max(float(axial_half_length), tube_radius)
    R = RotationMatrix.MakeFromOneVector(n, 2).matrix()
    u, v = R[:, 0], R[:, 1]
    th = np.linspace(0.0, 2 * np.pi, n_major, endpoint=False)
    ph = np.linspace(0.0, 2 * np.pi, n_minor, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    er = np.cos(T)[..., None] * u + np.sin(T)[..., None] * v
    pts = c + (radius + tube_radius * np.cos(P))[..., None] * er + (h * np.sin(P))[..., None] * n
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    cc = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, d], -1).reshape(-1, 3)])
    return np.ascontiguousarray(pts.reshape(-1, 3).T), np.ascontiguousarray(faces.T.astype(np.int32))


def coil_loops(source) -> list:
    """Winding loops of a current source: a list of dicts (name, center, axis, radius, length) in m.

    Electromagnets give one loop (``length`` = axial winding length); a Helmholtz/Maxwell pair gives
    its two loops at center +- (separation / 2) axis. Ideal pairs (no radius) have no geometry and
    are skipped.
    """
    out = []
    names = list(getattr(source, "input_names", ()) or [])
    for j, coil in enumerate(getattr(source, "coils", ())):
        name = names[j] if j < len(names) else f"coil{j}"
        radius = getattr(coil, "radius", None)
        if radius is None:
            continue
        c = np.asarray(coil.center, float)
        n = np.asarray(coil.axis, float)
        n = n / np.linalg.norm(n)
        sep = getattr(coil, "separation", None)
        if sep is not None:  # a coil pair
            for k, s in enumerate((0.5, -0.5)):
                out.append(dict(name=f"{name}_{k}", center=c + s * sep * n, axis=n, radius=float(radius), length=0.0))
        else:
            out.append(dict(name=name, center=c, axis=n, radius=float(radius),
                            length=float(getattr(coil, "length", 0.0) or 0.0)))
    return out


def grid_points(center, size, counts) -> np.ndarray:
    """(N, 3) points of a regular grid of ``counts`` filling the box ``center +- size / 2`` (m)."""
    c = np.asarray(center, float).reshape(3)
    s = np.asarray(size, float).reshape(3)
    n = np.asarray(counts, int).reshape(3)
    axes = [c[i] + (np.linspace(-0.5, 0.5, n[i]) * s[i] if n[i] > 1 else np.zeros(1)) for i in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def sample_trajectory(model, max_points: int = 2000, spacing: float = 5e-4) -> np.ndarray:
    """Desired positions (N, 3) of a trajectory model (``evaluate(t) -> (p, v, heading)``).

    Sampled uniformly in time over [0, end_time] with N <= max_points and about ``spacing`` (m)
    between points at the path speed; a held pose gives one point.
    """
    end = float(getattr(model, "end_time", 0.0) or 0.0)
    if end <= 0:
        return np.asarray(model.evaluate(0.0)[0], float).reshape(1, 3)
    speed = float(getattr(model, "speed", 0.0) or 0.0)
    n = int(np.clip(end * speed / spacing if speed > 0 else max_points, 2, max_points))
    return np.array([np.asarray(model.evaluate(t)[0], float) for t in np.linspace(0.0, end, n)])


def _rotation_z_to(v) -> RotationMatrix:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if not (n > 1e-300 and np.isfinite(n)):
        return RotationMatrix()
    return RotationMatrix.MakeFromOneVector(v / n, 2)  # Drake rejects |v| < 1e-10: a tiny force is still a direction


# ---------------------------------------------------------------------------------------------
# Arrows (shaft + head) animated with time_in_recording
# ---------------------------------------------------------------------------------------------
_FLIP = RotationMatrix.MakeXRotation(np.pi)


class MeshcatArrow:
    """An arrow at ``path``: base at p, along v, length L.

    Nodes (a node's transform and scale are kept apart: SetTransform resets the scale):
    path (pose, visible), path/shaft (scale z), path/shaft/body (fixed z offset, cylinder of length 1),
    path/head (tip offset), path/head/tip (scale, cone pointing -z from its apex).
    """

    def __init__(self, meshcat, path: str, radius: float, rgba: Rgba):
        self.meshcat, self.path, self.radius = meshcat, path, radius
        self.head_length = 4.0 * radius
        meshcat.SetObject(f"{path}/shaft/body", Cylinder(radius, 1.0), rgba)
        meshcat.SetTransform(f"{path}/shaft/body", RigidTransform([0.0, 0.0, 0.5]))
        meshcat.SetObject(f"{path}/head/tip", MeshcatCone(self.head_length, 2.0 * radius, 2.0 * radius), rgba)
        self._visible = None

    def update(self, p, direction, length: float, t: float):
        m = self.meshcat
        show = bool(length > 1e-9 and np.all(np.isfinite(p)))
        if show != self._visible:
            m.SetProperty(self.path, "visible", show, t)
            self._visible = show
        if not show:
            return
        head = min(1.0, length / self.head_length)  # short arrows: shrink the head with them
        shaft = length - head * self.head_length
        m.SetTransform(self.path, RigidTransform(_rotation_z_to(direction), np.asarray(p, float)), t)
        m.SetProperty(f"{self.path}/shaft", "scale", [1.0, 1.0, max(shaft, 1e-9)], t)
        m.SetTransform(f"{self.path}/head", RigidTransform(_FLIP, [0.0, 0.0, length]), t)
        m.SetProperty(f"{self.path}/head/tip", "scale", [head, head, head], t)


# ---------------------------------------------------------------------------------------------
