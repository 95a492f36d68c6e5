"""Issue 16 (real time): start-up shortcuts and caches give the same values as the slow path."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2  # the independent reference (the package avoids importing scipy.stats)

from magdrake.models.tracking.ekf import chi2_threshold


@pytest.mark.parametrize("p", [0.0, 0.5, 0.95, 0.999, 0.999999, 1.0])
@pytest.mark.parametrize("dof", [1, 2, 3, 7, 48, 75])
def test_chi2_threshold_equals_scipy_stats(p, dof):
    want = chi2.ppf(p, dof)
    got = chi2_threshold(p, dof)
    assert got == pytest.approx(want, rel=1e-14, abs=0.0) or (np.isinf(want) and np.isinf(got))


def test_chi2_threshold_edges():
    assert np.isnan(chi2_threshold(0.9, 0)) and np.isnan(chi2_threshold(1.5, 3))


# ------------------------------------------------------------------ magdrake.cache
def test_cache_roundtrip_keys_disable_and_bound(tmp_path, monkeypatch):
    from magdrake.models import cache

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path / "c"))
    calls = []

    def compute():
        calls.append(1)
        return {"a": np.arange(5.0) / 3.0, "b": np.array("text")}

    st = {}
    a1 = cache.cached_arrays("t", ["x", 1], compute, stats=st)
    assert not st["hit"] and st["path"].parent.parent == tmp_path / "c"
    a2 = cache.cached_arrays("t", ["x", 1], compute, stats=st)
    assert st["hit"] and len(calls) == 1
    assert np.array_equal(a1["a"], a2["a"]) and a2["a"].tobytes() == (np.arange(5.0) / 3.0).tobytes()
    assert str(a2["b"]) == "text"
    cache.cached_arrays("t", ["x", 2], compute)  # another key: computed
    assert len(calls) == 2
    # a corrupt entry is dropped and recomputed
    st["path"].write_bytes(b"not a zip")
    cache.cached_arrays("t", ["x", 1], compute, stats=st)
    assert not st["hit"] and len(calls) == 3
    # disabled: always computed, nothing stored
    monkeypatch.setenv("MAGDRAKE_CACHE", "0")
    cache.cached_arrays("t", ["y"], compute, stats=st)
    assert st["path"] is None and not (tmp_path / "c" / "t").joinpath("x").exists()
    monkeypatch.delenv("MAGDRAKE_CACHE")
    # size bound: the least recently used entries go
    monkeypatch.setenv("MAGDRAKE_CACHE_MAX_MB", "0.003")  # 3 kB: room for about one 2.4 kB entry
    big = lambda: {"z": np.zeros(300)}  # noqa: E731
    cache.cached_arrays("t", ["big", 1], big)
    cache.cached_arrays("t", ["big", 2], big)
    left = list((tmp_path / "c").glob("*/*.npz"))
    assert sum(p.stat().st_size for p in left) <= 3000 and len(left) >= 1
    monkeypatch.setenv("MAGDRAKE_CACHE_MAX_MB", "lots")
    with pytest.raises(ValueError, match="MAGDRAKE_CACHE_MAX_MB"):
        cache.max_bytes()


def test_cache_location_defaults(monkeypatch, tmp_path):
    from magdrake.models import cache

    monkeypatch.delenv("MAGDRAKE_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_dir() == tmp_path / "magdrake"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache.cache_dir() == Path.home() / ".cache" / "magdrake"


def test_cached_bundled_anatomy_equals_the_parsed_files(tmp_path, monkeypatch):
    """A warm load of a bundled anatomy gives the same arrays as parsing its text files."""
    from magdrake import environment_anatomy as ea
    from magdrake.models.anatomy.anatomy_files import bundled_anatomy_dir, read_anatomy
    from magdrake.scenario import EnvironmentConfig

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path))
    ref = read_anatomy(bundled_anatomy_dir(), "vascular_phantom")  # the text files parsed, no cache
    for _ in range(2):  # cold, then warm (from the .npz)
        ea._load_cached.cache_clear()
        a = ea.load_environment_anatomy(EnvironmentConfig(anatomy="vascular_phantom"))
        for k in ("wall_vertices", "wall_faces", "lumen_vertices", "lumen_faces", "tet_vertices", "tets"):
            assert np.array_equal(getattr(a, k), getattr(ref, k)), k
        assert [b.points.tolist() for b in a.branches] == [b.points.tolist() for b in ref.branches]
    assert len(list(tmp_path.glob("anatomy_meshes/*.npz"))) == 1


def test_cached_statics_table_equals_the_solve(tmp_path, monkeypatch):
    """The rod's feed-forward statics table from the cache equals a fresh solve, bit for bit,
    and a changed input (the bending stiffness) is a new entry."""
    import types

    from pydrake.math import RigidTransform

    from magdrake.builders.rod_feedforward import statics_table
    from magdrake.models.rod_statics import tip_wrench_table
    from magdrake.models.trajectory import PathTrajectory

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path))
    path = PathTrajectory([[0.1, 0, 0], [0.13, 0.004, 0], [0.16, 0.012, 0.002]], speed=0.01)
    rc = types.SimpleNamespace(introducer_length=0.1, statics_force_scale=0.0)
    h = types.SimpleNamespace(params=types.SimpleNamespace(length=0.1, bending_rigidity=2e-5), X_WEntry=RigidTransform())
    tables = [statics_table(rc, h, path, 0.0, dq=5e-3) for _ in range(2)]
    assert len(list(tmp_path.glob("rod_statics/*.npz"))) == 1
    q, F, tau, heading = tables[0]
    s = np.clip(q, 0.0, path.total_length)
    F0, tau0, _, H0 = tip_wrench_table(np.array([0.1, 0, 0]), np.array([1.0, 0, 0]), path.position_at_arclength(s),
                                       path.tangent_at_arclength(s), q, 2e-5, with_tangents=True)
    for t in tables:
        assert np.array_equal(t[1], F0) and np.array_equal(t[2], tau0) and np.array_equal(t[3], H0)
    h.params.bending_rigidity = 3e-5
    statics_table(rc, h, path, 0.0, dq=5e-3)
    assert len(list(tmp_path.glob("rod_statics/*.npz"))) == 2


def test_cached_wall_pieces_equal_the_ray_casts(tmp_path, monkeypatch):
    from magdrake.systems.lumen_contact import LumenGeometry

    monkeypatch.setenv("MAGDRAKE_CACHE_DIR", str(tmp_path))
    s = np.linspace(0.0, 0.03, 16)
    g = LumenGeometry([(np.column_stack([s, 0.002 * np.sin(60 * s), 0 * s]), np.full(16, 0.004))])
    ref = g.compute_wall_pieces(spacing=0.004, sectors=8)
    for _ in range(2):
        w = g.wall_pieces(spacing=0.004, sectors=8)
        for k in ("box_centres", "box_rotations", "box_sizes", "sphere_centres", "sphere_radii"):
            assert np.array_equal(getattr(w, k), getattr(ref, k)), k
    assert len(list(tmp_path.glob("wall_pieces/*.npz"))) == 1
    g.wall_pieces(spacing=0.005, sectors=8)
    assert len(list(tmp_path.glob("wall_pieces/*.npz"))) == 2


def test_rod_controller_state_copy_is_deep():
    """The controller state's fast __deepcopy__ gives an independent copy equal to copy.deepcopy's."""
    import copy

    from magdrake.models.pid import PID
    from magdrake.systems.rod.controller import _CtrlState

    pid = PID(1.0, 0.5, 0.1, dim=3, derivative_tau=0.01, output_limit=100.0, integral_limit=50.0)
    lat = PID(0.2, 0.0, 0.0, dim=3, derivative_tau=0.01)
    for k in range(3):
        pid.update(np.array([0.1, -0.2, 0.05 * k]), 0.005)
    s = _CtrlState(pid, lat, np.ones(6), np.array([1.0, 0, 0]), np.zeros(5), {"currents": np.arange(3.0), "t0": 0.5})
    a, b = copy.deepcopy(s), s.__class__.__deepcopy__(s, {})
    for c in (a, b):
        assert c.pid is not s.pid and c.backend["currents"] is not s.backend["currents"]
    outs = [c.pid.update(np.array([0.3, 0.1, -0.1]), 0.005) for c in (a, b)]
    assert np.array_equal(outs[0], outs[1])
    assert np.array_equal(a.pid.integral, b.pid.integral) and not np.array_equal(b.pid.integral, s.pid.integral)
    assert b.backend["t0"] == 0.5 and np.array_equal(b.backend["currents"], np.arange(3.0))
