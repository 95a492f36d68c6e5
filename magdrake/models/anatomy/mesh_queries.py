"""Generic queries on triangle meshes (faces as vertex-index triples): edges, boundary loops,
connected components, winding.  Shared by the mesh report (:mod:`.inspect`) and the centerline
extraction (:mod:`.voxel_lumen`).
"""
from __future__ import annotations

import numpy as np

__all__ = ["edge_face_counts", "boundary_loops", "count_components", "winding_consistent"]


def edge_face_counts(faces: np.ndarray):
    """Unique undirected edges (sorted index pairs) and the number of faces using each."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    es = np.sort(e, axis=1)
    uniq, counts = np.unique(es, axis=0, return_counts=True)
    return uniq, counts


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Vertex index cycles of the boundary (edges used by exactly one face), in order."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    uniq, counts = edge_face_counts(f)
    bset = {tuple(x) for x in uniq[counts == 1]}
    bdir = [tuple(d) for d in directed if (min(d), max(d)) in bset]
    nxt: dict[int, list[int]] = {}
    for a, b in bdir:
        nxt.setdefault(a, []).append(b)
    loops = []
    used: set[tuple[int, int]] = set()
    for a0, b0 in bdir:
        if (a0, b0) in used:
            continue
        loop = [a0]
        a, b = a0, b0
        used.add((a, b))
        while b != a0:
            loop.append(b)
            cands = [c for c in nxt.get(b, []) if (b, c) not in used]
            if not cands:
                break
            a, b = b, cands[0]
            used.add((a, b))
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def count_components(n_vertices: int, faces: np.ndarray) -> int:
    """Number of connected components of the faces (through shared vertices)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    used = np.unique(f)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices))
    _, labels = connected_components(g, directed=False)
    return int(len(np.unique(labels[used])))


def winding_consistent(faces: np.ndarray) -> bool:
    """Every manifold interior edge is traversed once in each direction by its two faces."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    uniq, inv, counts = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True,
                                  return_counts=True)
    inv = inv.ravel()
    forward = (directed[:, 0] < directed[:, 1]).astype(int)
    n_forward = np.bincount(inv, weights=forward, minlength=len(uniq))
    two = counts == 2
    return bool(np.all(n_forward[two] == 1))
