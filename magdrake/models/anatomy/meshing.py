"""Surface and tetrahedral meshing of procedural lumens (numpy, scikit-image, trimesh).

Pipeline for tubular anatomies (see docs/anatomies.md for the rationale):

1. the open-lumen field (smooth union of round cones, each open branch extended
   straight past its opening) is sampled on a regular grid (spacing ``h``) and
   its zero level set extracted with marching cubes (Lewiner et al. 2003,
   scikit-image);
2. the surface is remeshed isotropically to a target edge length (Botsch &
   Kobbelt 2004, ``gpytoolbox.remesh_botsch``);
3. it is cut by each opening plane and remeshed with the cut boundary fixed,
   leaving the *lumen surface* with one boundary loop per opening (normals
   point into the lumen);
4. the tissue wall is the lumen surface extruded by ``thickness`` along smoothed
   field gradients in ``K`` layers (prisms), each prism split into three
   tetrahedra with the minimum-global-index diagonal rule, which makes the
   splits of neighbouring prisms agree (a conforming mesh).  Its boundary (inner
   surface + outer surface + rims at the openings) is the closed wall surface.
"""

from __future__ import annotations

import warnings

import numpy as np

from .sdf import Grid, TubeNetwork, evaluate_on_grid, field_gradient

__all__ = [
    "lumen_surface",
    "extrude_shell",
    "tet_volumes",
    "boundary_faces",
    "largest_component",
]


def tet_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes det[v1-v0, v2-v0, v3-v0]/6 of tetrahedra (positive = Drake's order)."""
    v = vertices[tets]
    a = v[:, 1] - v[:, 0]
    b = v[:, 2] - v[:, 0]
    c = v[:, 3] - v[:, 0]
    return np.einsum("ij,ij->i", np.cross(a, b), c) / 6.0


def boundary_faces(tets: np.ndarray) -> np.ndarray:
    """Faces used by exactly one tetrahedron, oriented with outward normals.

    For a positively oriented tet (0,1,2,3) the outward faces are
    (1,2,3), (0,3,2), (0,1,3), (0,2,1).
    """
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    faces = tets[:, local].reshape(-1, 3)
    key = np.sort(faces, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inv.ravel()] == 1]


def largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the face-connected component with the most faces; drop unused vertices."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    comps = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(faces)))
    if len(comps) > 1:
        big = max(comps, key=len)
        keep = np.zeros(len(faces), dtype=bool)
        keep[big] = True
        faces = faces[keep]
    used = np.unique(faces)
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[faces]


def _clean(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True, validate=False)
    mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    return largest_component(np.asarray(mesh.vertices), np.asarray(mesh.faces))


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    v = vertices[faces]
    return float(np.einsum("ij,ij->i", np.cross(v[:, 0], v[:, 1]), v[:, 2]).sum() / 6.0)


def _boundary_edges(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    return u[cnt == 1]


def lumen_surface(
    net: TubeNetwork,
    grid_spacing: float,
    edge_length: float,
    remesh_iterations: int = 10,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Open lumen surface (vertices (N,3) m, faces (M,3)), normals pointing into the lumen.

    The zero level set of the open-lumen field (branches with their straight
    extensions beyond the openings) is extracted by marching cubes on a grid
    of ``grid_spacing``, remeshed isotropically to ``edge_length`` (Botsch &
    Kobbelt 2004, ``gpytoolbox.remesh_botsch``, projected on the marching-cubes
    surface), then cut by each opening plane (vertices closer than
    0.3 ``edge_length`` to the plane are first snapped onto it) and remeshed
    again with the cut boundary fixed.  Returns also a dict with the volume of
    the closed surface before cutting, the grid shape and, per vertex, the
    index of the opening whose boundary it lies on (-1 if none).  Raises
    RuntimeError if a surface is not watertight/manifold or an opening does
    not leave exactly one boundary loop.
    """
    import trimesh
    from skimage.measure import marching_cubes

    with warnings.catch_warnings():  # gpytoolbox 0.3.8 imports numpy.core / scipy.ndimage.filters names
        warnings.simplefilter("ignore", DeprecationWarning)  # deprecated there: not the user's to fix
        import gpytoolbox

    if grid_spacing <= 0 or edge_length <= 0:
        raise ValueError(f"grid_spacing and edge_length must be > 0 m, got {grid_spacing}, {edge_length}")
    h = grid_spacing
    open_net = TubeNetwork(net.branches, [])
    lo, hi = open_net.bounds()
    lo = lo - 3.0 * h
    hi = hi + 3.0 * h
    shape = tuple(int(v) for v in np.ceil((hi - lo) / h).astype(int) + 1)
    vol = evaluate_on_grid(open_net, Grid(lo, h, shape), band=2.0 * h)
    # keep values off the iso-level so marching cubes never emits coincident vertices
    eps = np.float32(1e-3 * h)
    vol = np.where(np.abs(vol) < eps, np.where(vol < 0, -eps, eps), vol)
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(h,) * 3, allow_degenerate=False)
    verts, faces = _clean(verts.astype(np.float64) + lo, faces.astype(np.int64))
    n_mc = len(faces)
    if _signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1]
    verts, faces = gpytoolbox.remesh_botsch(verts, faces.astype(np.int32), remesh_iterations, edge_length, True)
    verts, faces = _clean(np.asarray(verts, np.float64), np.asarray(faces, np.int64))
    closed = trimesh.Trimesh(verts, faces, process=False)
    if not (closed.is_watertight and closed.is_winding_consistent):
        raise RuntimeError("remeshed closed lumen surface is not watertight/consistently wound")
    if _signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1]
    volume = _signed_volume(verts, faces)

    # cut at the openings; keep the side dot(p - c, n) <= 0 (outward normals kept)
    def _local(p, o):
        ax = (p - o.center) @ o.normal
        rad = np.linalg.norm(p - o.center - ax[:, None] * o.normal, axis=1)
        return ax, (rad < 1.5 * o.radius + 2.0 * edge_length) & (ax > -2.0 * edge_length) & (ax < 3.0 * o.radius + 2.0 * edge_length)

    for o in net.openings:
        d, near = _local(verts, o)
        snap = near & (np.abs(d) < 0.3 * edge_length)
        verts[snap] -= d[snap, None] * o.normal
        _, fsel = _local(verts[faces].mean(axis=1), o)
        fidx = np.flatnonzero(fsel)
        verts, faces, _ = trimesh.intersections.slice_faces_plane(
            verts, faces, plane_normal=-o.normal, plane_origin=o.center, face_index=fidx
        )
        verts, faces = _clean(np.asarray(verts, np.float64), np.asarray(faces, np.int64))
    verts, faces = gpytoolbox.remesh_botsch(verts, faces.astype(np.int32), max(3, remesh_iterations // 2), edge_length, True)
    verts, faces = _clean(np.asarray(verts, np.float64), np.asarray(faces, np.int64))

    bedges = _boundary_edges(faces)
    bverts = np.unique(bedges)
    owner = np.full(len(verts), -1, dtype=np.int64)
    for i, o in enumerate(net.openings):
        d = (verts[bverts] - o.center) @ o.normal
        r = np.linalg.norm(verts[bverts] - o.center - d[:, None] * o.normal, axis=1)
        mine = bverts[(np.abs(d) < 1e-3 * edge_length) & (r < 1.5 * o.radius)]
        owner[mine] = i
        verts[mine] -= ((verts[mine] - o.center) @ o.normal)[:, None] * o.normal
    if np.any(owner[bverts] < 0):
        raise RuntimeError("lumen boundary has vertices that belong to no opening")
    comps = trimesh.graph.connected_components(bedges, nodes=bverts)
    if len(comps) != len(net.openings):
        raise RuntimeError(f"expected {len(net.openings)} boundary loops (openings), found {len(comps)}")
    ne = trimesh.Trimesh(verts, faces, process=False)
    if not ne.is_winding_consistent:
        raise RuntimeError("open lumen surface is not consistently wound")
    faces = faces[:, ::-1]  # normals into the lumen
    info = {"closed_volume_m3": volume, "grid_shape": shape, "marching_cubes_faces": n_mc, "opening_of_vertex": owner}
    return verts, faces, info


def _vertex_neighbours(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.vstack([e, e[:, ::-1]])
    e = np.unique(e, axis=0)
    return e[:, 0], e[:, 1]


def extrude_shell(
    net: TubeNetwork,
    vertices: np.ndarray,
    faces: np.ndarray,
    opening_of_vertex: np.ndarray,
    thickness: float,
    layers: int = 2,
    smoothing_iterations: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Tetrahedral wall of ``thickness`` (m) outside the lumen surface, ``layers`` prism layers.

    ``faces`` must have normals pointing into the lumen.  Vertices move along
    the normalised field gradient (away from the lumen), smoothed by
    ``smoothing_iterations`` Jacobi averages over mesh neighbours; vertices of
    an opening's boundary move within that opening's plane so the rim is
    planar.  Returns (tet_vertices, tets) with all tets positively oriented;
    raises RuntimeError if any prism would be inverted.
    """
    if thickness <= 0:
        raise ValueError(f"thickness must be > 0 m, got {thickness}")
    if layers < 2:
        raise ValueError(f"layers must be >= 2 (interior vertices for hydroelastics), got {layers}")
    n = len(vertices)
    g = field_gradient(net, vertices)
    m = g / np.linalg.norm(g, axis=1, keepdims=True)
    src, dst = _vertex_neighbours(faces, n)

    def _planar(m):
        for i, o in enumerate(net.openings):
            sel = opening_of_vertex == i
            m[sel] -= (m[sel] @ o.normal)[:, None] * o.normal
        return m / np.linalg.norm(m, axis=1, keepdims=True)

    m = _planar(m)
    for _ in range(smoothing_iterations):
        acc = np.zeros_like(m)
        np.add.at(acc, src, m[dst])
        m = _planar(m + acc / np.maximum(np.bincount(src, minlength=n), 1)[:, None])
    K = int(layers)
    tv = np.vstack([vertices + (k * thickness / K) * m for k in range(K + 1)])

    order = np.argsort(faces, axis=1, kind="stable")
    srt = np.take_along_axis(faces, order, axis=1)
    # parity of the sorting permutation: even -> sorted keeps orientation
    even = {(0, 1, 2), (1, 2, 0), (2, 0, 1)}
    perm_sign = np.array([1 if tuple(r) in even else -1 for r in order.tolist()])
    # tets (p0,q0,r0,x) with x above are negative when (p,q,r) has the face orientation
    # (normal into the lumen, extrusion away from it); flip to positive.
    expected = -perm_sign
    tets = []
    for k in range(K):
        p0, q0, r0 = (srt + k * n).T
        p1, q1, r1 = (srt + (k + 1) * n).T
        for t in ((p0, q0, r0, r1), (p0, q0, r1, q1), (p0, q1, r1, p1)):
            t = np.stack(t, axis=1)
            t = np.where((expected < 0)[:, None], t[:, [1, 0, 2, 3]], t)
            tets.append(t)
    tets = np.vstack(tets).astype(np.int64)
    vol = tet_volumes(tv, tets)
    if np.any(vol <= 0):
        raise RuntimeError(
            f"{int((vol <= 0).sum())} of {len(tets)} wall tetrahedra are inverted; "
            "reduce thickness or increase the junction blend radius"
        )
    return tv, tets
