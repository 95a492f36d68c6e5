"""Issue 16 goal 3 (start-up): the bundled anatomies' text meshes come from the per-user start-up
cache keyed on their files and parsing code; the Drake mesh texts are formatted in blocks.

References: the text files parsed again (the cache must give the same arrays), and the
line-by-line f-string formatting the block formatting replaced (kept here only as the oracle)."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from magdrake.models.anatomy import anatomy_files as af
from magdrake.models.anatomy.tet_mesh import obj_text, vtk_text


def _vtk_lines(v, t, *, title="magdrake tets", digits=17):  # the former implementation: the oracle
    f = f"{{:.{int(digits)}g}}"
    lines = ["# vtk DataFile Version 3.0", title, "ASCII", "DATASET UNSTRUCTURED_GRID", f"POINTS {len(v)} double"]
    lines += [f"{f.format(x)} {f.format(y)} {f.format(z)}" for x, y, z in v]
    lines.append(f"CELLS {len(t)} {5 * len(t)}")
    lines += [f"4 {a} {b} {c} {d}" for a, b, c, d in t]
    lines.append(f"CELL_TYPES {len(t)}")
    lines += ["10"] * len(t)
    return "\n".join(lines) + "\n"


def _obj_lines(v, f):  # the former plant.anatomy_contact.obj_text, line by line: the oracle
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("digits", [9, 17])
def test_vtk_and_obj_text_equal_the_line_by_line_text(digits):
    rng = np.random.default_rng(3)
    v = rng.normal(size=(200, 3)) * np.array([1e-3, 1.0, 1e4])
    v[0] = [-0.0, 5e-324, 1.0 / 3.0]
    t = rng.integers(0, 200, size=(500, 4))
    assert vtk_text(v, t, title="x", digits=digits) == _vtk_lines(v, t, title="x", digits=digits)
    assert vtk_text(v[:0], t[:0]) == _vtk_lines(v[:0], t[:0])
    assert obj_text(v, t[:, :3]) == _obj_lines(v, t[:, :3])


def test_obj_text_is_the_anatomy_contact_text():
    # the wall mesh Drake gets (plant.anatomy_contact uses tet_mesh.obj_text) on a real anatomy
    a = af.load_bundled_anatomy("aortic_arch")
    assert obj_text(a.wall_vertices, a.wall_faces) == _obj_lines(a.wall_vertices, a.wall_faces)


def _copy_anatomy(src, dst, name):
    dst.mkdir()
    for f in af.anatomy_mesh_files(src, name) + [src / f"{name}_meta.json"]:
        shutil.copy2(f, dst / f.name)


def test_cached_anatomy_meshes_hit_miss_and_damage(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path / "cache"))
    name = "aortic_arch"
    d = tmp_path / "anat"
    _copy_anatomy(af.bundled_anatomy_dir(), d, name)
    want = af.read_anatomy_meshes(d, name)
    st = {}
    got = af.cached_anatomy_meshes(d, name, stats=st)
    assert not st["hit"]
    again = af.cached_anatomy_meshes(d, name, stats=st)
    assert st["hit"]
    for k in want:
        assert got[k].dtype == want[k].dtype and again[k].tobytes() == want[k].tobytes(), k
    # the whole anatomy read through the cache equals the parsed one
    a, b = af.read_anatomy(d, name), af.read_anatomy(d, name, again)
    assert a.tets.tobytes() == b.tets.tobytes() and sorted(a.targets) == sorted(b.targets)

    # an input changed: a miss, and the new contents are what is returned
    wall = d / f"{name}_wall.obj"
    text = wall.read_text().splitlines()
    i = next(k for k, s in enumerate(text) if s.startswith("v "))
    text[i] = "v 1.5 2.5 3.5"
    wall.write_text("\n".join(text) + "\n")
    os.utime(wall, ns=(wall.stat().st_atime_ns, wall.stat().st_mtime_ns + 10**9))
    changed = af.cached_anatomy_meshes(d, name, stats=st)
    assert not st["hit"]
    assert changed["wall_v"][0].tolist() == [1.5, 2.5, 3.5]
    assert af.cached_anatomy_meshes(d, name, stats=st)["wall_v"][0].tolist() == [1.5, 2.5, 3.5] and st["hit"]

    # a damaged entry is recomputed, not an error
    st["path"].write_bytes(st["path"].read_bytes()[:100])
    fixed = af.cached_anatomy_meshes(d, name, stats=st)
    assert not st["hit"] and fixed["tets"].tobytes() == want["tets"].tobytes()
    assert af.cached_anatomy_meshes(d, name, stats=st) is not None and st["hit"]


def test_cached_anatomy_meshes_key_has_the_parsing_code(tmp_path, monkeypatch):
    """Another parser (the module's source) is another key."""
    from magdrake.models import cache

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path / "cache"))
    seen = []
    real = cache.source_stamp
    monkeypatch.setattr(cache, "source_stamp", lambda *m: (seen.append(m), real(*m))[1])
    st = {}
    af.cached_anatomy_meshes(af.bundled_anatomy_dir(), "aortic_arch", stats=st)
    assert seen and seen[-1][0] is af
    monkeypatch.setattr(cache, "source_stamp", lambda *m: ["another parser"])
    af.cached_anatomy_meshes(af.bundled_anatomy_dir(), "aortic_arch", stats=st)
    assert not st["hit"]


def test_cache_not_writable_still_loads(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.write_text("a file where the cache folder should be")  # mkdir fails: nothing stored
    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(ro))
    st = {}
    got = af.cached_anatomy_meshes(af.bundled_anatomy_dir(), "aortic_arch", stats=st)
    assert not st["hit"] and len(got["tets"]) > 0


def _shoot_numpy(p0, t0, M0, F, ell, EI, n):  # the former vectorised RK4 of eq. (2): the oracle
    h = ell / n
    r, t, M = np.repeat(p0[None], len(M0), 0), np.repeat(t0[None], len(M0), 0), M0.copy()
    rhs = lambda t, M: (np.cross(M / EI, t), np.cross(F, t))  # noqa: E731
    for _ in range(n):
        k1t, k1m = rhs(t, M)
        t2, M2 = t + 0.5 * h * k1t, M + 0.5 * h * k1m
        k2t, k2m = rhs(t2, M2)
        t3, M3 = t + 0.5 * h * k2t, M + 0.5 * h * k2m
        k3t, k3m = rhs(t3, M3)
        t4, M4 = t + h * k3t, M + h * k3m
        k4t, k4m = rhs(t4, M4)
        r = r + h / 6.0 * (t + 2.0 * t2 + 2.0 * t3 + t4)
        t = t + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
        t = t / np.linalg.norm(t, axis=1, keepdims=True)
        M = M + h / 6.0 * (k1m + 2.0 * k2m + 2.0 * k3m + k4m)
    return r, t, M


def test_rod_statics_shooting_on_floats_is_the_vectorised_rk4_bit_for_bit():
    """The float-by-float RK4 (start-up: the cold statics table of case2, 22 s -> 1.3 s) does the
    vectorised numpy RK4's operations in its order: the same bits, so a table computed by either
    is the same table."""
    from magdrake.models import rod_statics as rs

    rng = np.random.default_rng(7)
    for K in (1, 5, 6):
        p0, t0 = rng.normal(size=3), rng.normal(size=3)
        t0 /= np.linalg.norm(t0)
        M0, F = rng.normal(size=(K, 3)) * 1e-3, rng.normal(size=(K, 3)) * 1e-2
        ell, EI = 0.31, 1.7e-3
        n = 124
        want = _shoot_numpy(p0, t0, M0, F, ell, EI, n)
        got = rs._shoot(p0, t0, M0, F, ell, EI, n)
        for g, w in zip(got, want):
            assert g.shape == w.shape and g.tobytes() == w.tobytes()
        full = rs._shoot(p0, t0, M0, F, ell, EI, n, keep=True)
        assert [a.shape for a in full] == [(n + 1, K, 3)] * 3
        for g, w in zip(full, want):
            assert g[-1].tobytes() == w.tobytes()
        assert full[0][0].tolist() == [p0.tolist()] * K


def test_wall_piece_rays_cast_in_one_batch_equal_one_by_one():
    """compute_wall_pieces casts all of a branch's rays at once (cold start-up: 1.7-2.4x
    sooner); each ray's result must be the one it gets cast alone (different tmax per ray too)."""
    from magdrake.models.anatomy.lumen_geometry import LumenGeometry

    g = LumenGeometry.from_anatomy(af.load_bundled_anatomy("vascular_phantom"))
    p, r = g.branches[0]
    rng = np.random.default_rng(5)
    idx = rng.integers(0, len(p), 12)
    u = rng.normal(size=(12, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    tmax = 1.25 * r[idx] + 0.004
    t_all, n_all, ok_all = g._cast(p[idx], u, tmax)
    assert ok_all.any()
    for k in range(12):
        t1, n1, ok1 = g._cast(p[idx[k]][None], u[k][None], float(tmax[k]))
        assert t1[0] == t_all[k] and ok1[0] == ok_all[k] and n1[0].tobytes() == n_all[k].tobytes()


def test_build_stages_report_cache_misses_without_ending_the_stage(tmp_path, monkeypatch):
    """A cold build says what it computes (progress of a long build); a warm one says nothing."""
    from magdrake.builders.stages import mark_stage, reporting_build_stages
    from magdrake.models import cache

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path))
    for cold in (True, False):
        got = []
        with reporting_build_stages(lambda name, s: got.append((name, s))):
            cache.cached_arrays("table", ["k", 1], lambda: {"x": np.ones(3)})
            mark_stage("anatomy")
        names = [n for n, _ in got]
        if cold:
            assert len(names) == 2 and "computing table" in names[0] and names[1] == "anatomy"
            assert 0 <= got[0][1] <= got[1][1]
        else:
            assert names == ["anatomy"]
    assert cache.MISS_REPORTER.get() is None  # outside the with: no reporter
    cache.cached_arrays("table", ["k", 2], lambda: {"x": np.ones(3)})  # a miss with nobody told: fine


def test_prune_removes_stale_temporary_files(tmp_path, monkeypatch):
    from magdrake.models import cache

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path))
    (tmp_path / "k").mkdir()
    old, new = tmp_path / "k" / "a.tmp", tmp_path / "k" / "b.tmp"
    old.write_bytes(b"x" * 10)
    new.write_bytes(b"y" * 10)
    os.utime(old, (0, 0))
    cache.prune()
    assert not old.exists() and new.exists()  # a write in progress (new) is left alone
