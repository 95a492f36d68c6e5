"""Tetrahedral tissue meshes: signed volumes and orientation, boundary faces, interior vertices,
the checks a compliant-hydroelastic volume must pass and the refinement that makes a volume pass
them.  Pure numpy."""
from __future__ import annotations

import numpy as np


__all__ = ["tet_signed_volumes", "fix_tet_orientation", "tet_boundary_faces", "interior_vertex_mask",
           "check_soft_volume", "problematic_simplices", "refine_volume_for_soft", "vtk_text", "obj_text"]


def tet_signed_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volume of each tetrahedron: V = det[b - a, c - a, d - a] / 6 (Gmsh/Drake sign)."""
    v = np.asarray(vertices, dtype=float)
    t = np.asarray(tets, dtype=np.int64)
    a, b, c, d = (v[t[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def fix_tet_orientation(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, int]:
    """Swap vertices 2 and 3 of every tet with negative signed volume -> (tets, n_fixed)."""
    t = np.array(tets, dtype=np.int64, copy=True)
    neg = tet_signed_volumes(vertices, t) < 0.0
    t[neg, 2], t[neg, 3] = t[neg, 3].copy(), t[neg, 2].copy()
    return t, int(neg.sum())


def tet_boundary_faces(tets: np.ndarray) -> np.ndarray:
    """Triangles used by exactly one tet (the volume's boundary), outward-oriented for V > 0.

    For a positively oriented tet (a, b, c, d) the outward faces are (b, c, d), (a, d, c),
    (a, b, d), (a, c, b).
    """
    t = np.asarray(tets, dtype=np.int64)
    faces = np.concatenate(
        [t[:, [1, 2, 3]], t[:, [0, 3, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 1]]], axis=0
    )
    n = int(t.max()) + 1 if len(t) else 1
    if n < 2**21:  # sorted triple packed in one int64: much faster than unique(axis=0)
        key = _row_keys(faces, n)
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(
            np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True
        )
    return faces[counts[inverse.ravel()] == 1]


def interior_vertex_mask(n_vertices: int, tets: np.ndarray) -> np.ndarray:
    """True for vertices used by a tet and not on the boundary surface."""
    used = np.zeros(n_vertices, dtype=bool)
    used[np.asarray(tets, dtype=np.int64).ravel()] = True
    on_boundary = np.zeros(n_vertices, dtype=bool)
    on_boundary[tet_boundary_faces(tets).ravel()] = True
    return used & ~on_boundary


def check_soft_volume(vertices: np.ndarray, tets: np.ndarray, *, source: str = "volume") -> int:
    """Raise unless the tet mesh can be a compliant-hydroelastic (soft) body; return the
    number of interior vertices.

    Drake's compliant hydroelastic model assigns the pressure field p = E * (signed distance to
    the boundary) / (max depth), linear on each tet, which is zero on the boundary. With no
    interior vertex the field is identically zero and the body produces no contact force.
    """
    n_interior = int(interior_vertex_mask(len(vertices), tets).sum())
    if n_interior == 0:
        raise ValueError(
            f"{source}: tetrahedral mesh has no interior vertices (all {len(np.unique(tets))} "
            "used vertices lie on the boundary surface), so it cannot be used as a soft "
            "(compliant hydroelastic) body: Drake's pressure field is zero on the boundary and "
            "linear in each tet, hence zero everywhere (Drake itself refuses it: 'max distance to "
            "boundary ... is non-positive'). Refine it (in a scenario: environment.refine_volume: true, "
            "or --set environment.refine_volume=true; in Python: refine_volume_for_soft, or refine=True "
            "when converting), remesh it with interior nodes, or use the surface as a rigid anatomy."
        )
    return n_interior


def _edges_of_faces(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=0)
    return np.unique(np.sort(e, axis=1), axis=0)


def _row_keys(rows: np.ndarray, n: int) -> np.ndarray:
    """Integer key of sorted index rows (k, m) with entries < n (for set membership tests)."""
    r = np.sort(np.asarray(rows, dtype=np.int64), axis=1)
    key = np.zeros(len(r), dtype=np.int64)
    for j in range(r.shape[1]):
        key = key * n + r[:, j]
    return key


def problematic_simplices(vertices: np.ndarray, tets: np.ndarray) -> dict:
    """Simplices on which a boundary-distance pressure field is identically zero.

    Counts (as Drake's ``RefineVolumeMesh`` defines them): tets whose four vertices are all on
    the boundary surface, interior triangles whose three vertices are on the boundary, and
    interior edges whose two vertices are on the boundary. Returns a dict with keys "tets",
    "faces", "edges".
    """
    t = np.asarray(tets, dtype=np.int64)
    n = len(vertices)
    bfaces = tet_boundary_faces(t)
    onb = np.zeros(n, dtype=bool)
    onb[bfaces.ravel()] = True
    bad_tets = int(np.all(onb[t], axis=1).sum())
    faces = np.concatenate([t[:, [1, 2, 3]], t[:, [0, 3, 2]], t[:, [0, 1, 3]], t[:, [0, 2, 1]]])
    fk, fidx, fcount = np.unique(_row_keys(faces, n), return_index=True, return_counts=True)
    interior_faces = faces[fidx[fcount == 2]]
    bad_faces = int(np.all(onb[interior_faces], axis=1).sum())
    edges = np.concatenate([t[:, [i, j]] for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))])
    ek = np.unique(_row_keys(edges, n))
    surf_ek = _row_keys(_edges_of_faces(bfaces), n)
    interior_ek = np.setdiff1d(ek, surf_ek)
    a, b = interior_ek // n, interior_ek % n
    bad_edges = int((onb[a] & onb[b]).sum())
    return {"tets": bad_tets, "faces": bad_faces, "edges": bad_edges}


_TET_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_TET_FACES = ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1))


_EDGE_KEY_BASE = 2**31


def _bad_simplex_incidence(t: np.ndarray, onb: np.ndarray, kind: str, surf_edge_keys):
    """Rows (tet index, local vertex columns, simplex key) of simplices to split."""
    n = _EDGE_KEY_BASE if kind == "edge" else len(onb)
    if kind == "tet":
        bad = np.nonzero(np.all(onb[t], axis=1))[0]
        cols = np.tile(np.arange(4), (len(bad), 1))
        return bad, cols, bad.astype(np.int64)  # keys: unique per tet
    locs = _TET_EDGES if kind == "edge" else _TET_FACES
    simp = np.concatenate([t[:, list(c)] for c in locs])
    keys = _row_keys(simp, n)
    if kind == "edge":
        is_bad = np.all(onb[simp], axis=1)
        is_bad[is_bad] = ~np.isin(keys[is_bad], surf_edge_keys)
    else:
        _, inv, cnt = np.unique(keys, return_inverse=True, return_counts=True)
        is_bad = (cnt[inv.ravel()] == 2) & np.all(onb[simp], axis=1)
    rows = np.nonzero(is_bad)[0]
    tet_of = rows % len(t)
    cols = np.asarray(locs)[rows // len(t)]
    return tet_of, cols, keys[rows]


def refine_volume_for_soft(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Insert interior vertices so that a compliant-hydroelastic pressure field is non-zero.

    Same goal and order as Drake's ``RefineVolumeMesh`` (geometry/proximity/
    volume_mesh_refiner.h), done in numpy: a pressure field interpolated from the vertices'
    boundary distances vanishes on any simplex whose vertices all lie on the boundary, so each
    such (1) interior edge gets its midpoint, then each such (2) interior triangle its centroid,
    then each such (3) tetrahedron its centroid; every tet containing the simplex is split by
    stellar subdivision (one sub-tet per simplex vertex, replacing that vertex by the new point,
    which keeps the orientation positive and the mesh conforming). Simplices sharing a tet are
    split in successive rounds. New points are strictly inside the volume; the boundary surface
    is unchanged. Returns ``(vertices, tets, n_added_vertices)``.
    """
    v = np.asarray(vertices, dtype=float)
    t, _ = fix_tet_orientation(v, np.asarray(tets, dtype=np.int64))
    n0 = len(v)
    onb = np.zeros(n0, dtype=bool)
    bfaces = tet_boundary_faces(t)
    onb[bfaces.ravel()] = True
    surf_edge_keys = _row_keys(_edges_of_faces(bfaces), _EDGE_KEY_BASE)  # surface never changes
    for kind in ("edge", "face", "tet"):
        for _round in range(1000):
            tet_of, cols, keys = _bad_simplex_incidence(t, onb, kind, surf_edge_keys)
            if len(tet_of) == 0:
                break
            # independent set: a simplex is split this round if it is the lowest-keyed bad
            # simplex of every tet containing it
            ukeys, sid = np.unique(keys, return_inverse=True)
            sid = sid.ravel()
            owner = np.full(len(t), np.iinfo(np.int64).max)
            np.minimum.at(owner, tet_of, sid)
            ok_row = owner[tet_of] == sid
            ok_simplex = np.ones(len(ukeys), dtype=bool)
            np.logical_and.at(ok_simplex, sid, ok_row)
            sel = ok_simplex[sid]
            tet_of, cols, sid = tet_of[sel], cols[sel], sid[sel]
            chosen, first, new_local = np.unique(sid, return_index=True, return_inverse=True)
            new_local = new_local.ravel()
            pts = v[t[tet_of[first]][np.arange(len(first))[:, None], cols[first]]].mean(axis=1)
            new_ids = len(v) + np.arange(len(chosen))
            v = np.concatenate([v, pts])
            onb = np.concatenate([onb, np.zeros(len(chosen), dtype=bool)])
            subs = []
            for j in range(cols.shape[1]):
                sub = t[tet_of].copy()
                sub[np.arange(len(sub)), cols[:, j]] = new_ids[new_local]
                subs.append(sub)
            keep = np.ones(len(t), dtype=bool)
            keep[tet_of] = False
            t = np.concatenate([t[keep]] + subs)
        else:  # pragma: no cover - the loop provably terminates (each round splits >= 1)
            raise RuntimeError(f"refine_volume_for_soft: {kind} refinement did not terminate")
    return v, t, int(len(v) - n0)


def vtk_text(v: np.ndarray, t: np.ndarray, *, title: str = "magdrake tets", digits: int = 17) -> str:
    """Legacy VTK unstructured-grid text of the tets ``t`` (k, 4) on the vertices ``v`` (n, 3), m,
    with ``digits`` significant digits (17: the floats exactly); what Drake's ``Mesh`` reads as a
    volume through an ``InMemoryMesh``.

    Formatted by one ``%`` operation per block (``"%.9g" % x`` is ``format(x, ".9g")``): the
    same text as a line-by-line f-string, 5x sooner (63k tets: 0.05 s instead of 0.26 s)."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    t = np.asarray(t).reshape(-1, 4)
    f = f"%.{int(digits)}g"
    head = "\n".join(["# vtk DataFile Version 3.0", title, "ASCII", "DATASET UNSTRUCTURED_GRID",
                      f"POINTS {len(v)} double"]) + "\n"
    points = (f"{f} {f} {f}\n" * len(v)) % tuple(v.ravel().tolist())
    cells = ("4 %d %d %d %d\n" * len(t)) % tuple(t.astype(np.int64).ravel().tolist())
    return head + points + f"CELLS {len(t)} {5 * len(t)}\n" + cells + f"CELL_TYPES {len(t)}\n" + "10\n" * len(t)


def obj_text(v: np.ndarray, f: np.ndarray) -> str:
    """A triangle mesh (vertices (n, 3), faces (m, 3), 0-based) as Wavefront OBJ text, 9
    significant digits (formatted like :func:`vtk_text`: one ``%`` operation per block; the text
    the line-by-line ``"v {x:.9g} ..."`` / ``"f {a+1} ..."`` lines give, tests/test_startup_cache.py)."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    f = np.asarray(f).reshape(-1, 3)
    return (("v %.9g %.9g %.9g\n" * len(v)) % tuple(v.ravel().tolist())
            + ("f %d %d %d\n" * len(f)) % tuple((f.astype(np.int64) + 1).ravel().tolist()))
