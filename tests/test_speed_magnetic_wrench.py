"""The per-step fast paths of ``MagneticWrench`` (issue 3, speed) against independent references.

* ``dipole_field_and_gradient_at`` (one dipole, one point, Python floats) against magpylib's
  dipole field and the central-difference gradient of that field, and the closed-form on-axis
  field B = mu0 m / (2 pi z^3), dB_z/dz = -3 mu0 m / (2 pi z^4) (Jackson, sec. 5.6);
* the float path of ``MagneticWrench`` (few magnets: every capsule scenario) against magpylib:
  field B = sum of the sources' fields, torque m x B (eq. 14), force grad(m . B) (eq. 12) by
  central differences, and the reactions on body-carried sources by conservation of linear and
  angular momentum (the wrench of every applied force sums to zero about the world origin);
* the float path against the array path that it replaces on the same inputs (both computed here),
  with coils, fixed and carried dipoles, magnet offsets and a carried source offset X_BS;
* one evaluation per change of the inputs, shared by the force and the logged outputs.
"""
from __future__ import annotations

import magpylib
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.tree import BodyIndex
from scipy.constants import mu_0

from magdrake.models.dipole import dipole_field_and_gradient_at
from magdrake.models.field_sources import DipoleSource
from magdrake.systems.magnetic_wrench import MagneticWrench, RobotMagnet, SourceBinding


def _magpy_B(moments, positions, points):
    """Sum of magpylib dipole fields (T) at (N, 3) points."""
    B = np.zeros((len(points), 3))
    for m, p in zip(moments, positions):
        B += magpylib.misc.Dipole(position=p, moment=m).getB(points)
    return B


def _magpy_grad(moments, positions, point, h=1e-6):
    """G[i, j] = dB_i/dx_j of the magpylib field by central differences."""
    G = np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        G[:, j] = (_magpy_B(moments, positions, [point + e])[0] - _magpy_B(moments, positions, [point - e])[0]) / (2 * h)
    return G


def test_scalar_dipole_matches_magpylib_and_the_on_axis_closed_form():
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = rng.normal(size=3) * 0.5
        s = rng.normal(size=3) * 0.1
        p = s + rng.normal(size=3) * 0.1
        bx, by, bz, g = dipole_field_and_gradient_at(*m, *s, *p)
        B_ref = _magpy_B([m], [s], [p])[0]
        np.testing.assert_allclose([bx, by, bz], B_ref, rtol=1e-9, atol=1e-12 * np.linalg.norm(B_ref))
        G_ref = _magpy_grad([m], [s], p)
        np.testing.assert_allclose(np.reshape(g, (3, 3)), G_ref, rtol=1e-5, atol=1e-6 * np.abs(G_ref).max())
    mz, z = 0.7, 0.05  # on the axis of a z dipole
    bx, by, bz, g = dipole_field_and_gradient_at(0.0, 0.0, mz, 0.0, 0.0, 0.0, 0.0, 0.0, z)
    assert bx == by == 0.0
    assert bz == pytest.approx(mu_0 * mz / (2 * np.pi * z**3), rel=1e-12)
    assert g[8] == pytest.approx(-3 * mu_0 * mz / (2 * np.pi * z**4), rel=1e-12)
    assert g[0] == pytest.approx(1.5 * mu_0 * mz / (2 * np.pi * z**4), rel=1e-12)  # traceless, symmetric


def test_scalar_dipole_rejects_a_point_at_the_source_and_non_finite_input():
    with pytest.raises(ValueError, match="singular at the source"):
        dipole_field_and_gradient_at(0.0, 0.0, 1.0, 0.1, 0.2, 0.3, 0.1, 0.2, 0.3)
    with pytest.raises(ValueError, match="points must be finite"):
        dipole_field_and_gradient_at(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, np.nan, 0.2, 0.3)
    with pytest.raises(ValueError, match="moment must be finite"):
        dipole_field_and_gradient_at(np.inf, 0.0, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)


def _coils():
    from magdrake.builders.field_sources import CoilSetSource
    from magdrake.models.coil_pairs import HelmholtzPair, MaxwellPair

    c = np.zeros(3)
    coils = [HelmholtzPair(c, np.array([1.0, 0, 0]), radius=0.2, turns=100),
             MaxwellPair(c, np.array([0, 0, 1.0]), radius=0.25, turns=120)]
    return CoilSetSource("coils", coils, [10.0, 10.0], ["h", "m"])


def _wrench(coils: bool):
    """Bodies 1..3 carry magnets (2 with an offset), body 4 a dipole with an offset X_BS; a fixed
    dipole; optionally a coil set (command port ``coils_command``)."""
    magnets = [RobotMagnet("a", BodyIndex(1), np.array([0.1, 0.02, 0.0])),
               RobotMagnet("b", BodyIndex(2), np.array([0.0, 0.05, 0.03]), p_BM=np.array([0.01, -0.004, 0.002])),
               RobotMagnet("c", BodyIndex(3), np.array([0.0, 0.0, 0.2]), p_BM=np.array([0.0, 0.0, 0.006]))]
    X_BS = RigidTransform(RollPitchYaw(0.3, -0.2, 0.5), [0.0, 0.01, 0.03])
    sources = [SourceBinding(DipoleSource("fixed", moment_S=np.array([0.0, 5.0, 20.0]), position=np.array([0.0, 0.0, -0.2]))),
               SourceBinding(DipoleSource("carried", moment_S=np.array([30.0, 0.0, 5.0]), moving=True),
                             body_index=BodyIndex(4), X_BS=X_BS)]
    if coils:
        sources.append(SourceBinding(_coils()))
    return MagneticWrench(magnets, sources)


def _poses(rng):
    X = [RigidTransform()]
    for k in range(3):
        X.append(RigidTransform(RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(size=3) * 0.03))
    X.append(RigidTransform(RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3)), [0.02, -0.01, 0.17]))
    return X


def _context(w, poses, u=(2.0, -3.0)):
    ctx = w.CreateDefaultContext()
    w.get_input_port(0).FixValue(ctx, AbstractValue.Make(poses))
    if w.sources[-1].source.n_inputs:
        w.get_command_input_port("coils").FixValue(ctx, np.asarray(u, float))
    return ctx


def test_float_path_is_used_for_few_magnets():
    assert _wrench(False)._scalar is not None and _wrench(True)._scalar is not None


@pytest.mark.parametrize("coils", [False, True])
def test_float_path_equals_the_array_path(coils):
    rng = np.random.default_rng(7)
    w = _wrench(coils)
    for _ in range(10):
        poses = _poses(rng)
        ctx = _context(w, poses)
        fast = w.compute(ctx)
        r = w._compute([poses[i].GetAsMatrix34() for i in w._key_bodies],
                       {"coils": np.array([2.0, -3.0])} if coils else {})  # the array path
        for k in ("p", "m", "B", "G", "f", "tau"):
            np.testing.assert_allclose(fast[k], r[k], rtol=1e-12, atol=1e-12 * np.abs(r[k]).max(), err_msg=k)
        for (b1, g1), (b2, g2) in zip(fast["parts"], r["parts"]):
            np.testing.assert_allclose(b1, b2, rtol=1e-12, atol=1e-12 * np.abs(b2).max())
            np.testing.assert_allclose(g1, g2, rtol=1e-12, atol=1e-12 * np.abs(g2).max())
        forces = w.GetOutputPort("spatial_forces").Eval(ctx)
        slow = _wrench(coils)
        slow._scalar = None  # the same system on the array path
        forces_ref = slow.GetOutputPort("spatial_forces").Eval(_context(slow, poses))
        for F, Fr in zip(forces, forces_ref):
            assert int(F.body_index) == int(Fr.body_index)
            v, vr = F.F_Bq_W.get_coeffs(), Fr.F_Bq_W.get_coeffs()
            np.testing.assert_allclose(v, vr, rtol=1e-12, atol=1e-12 * np.abs(vr).max())


def test_float_path_against_magpylib_and_momentum_conservation():
    rng = np.random.default_rng(11)
    w = _wrench(False)
    for _ in range(5):
        poses = _poses(rng)
        ctx = _context(w, poses)
        # independent world quantities of the sources and magnets
        X_WS = poses[4] @ w.sources[1].X_BS
        src_m = [w.sources[0].source.moment_S, X_WS.rotation().matrix() @ w.sources[1].source.moment_S]
        src_p = [w.sources[0].source.position, X_WS.translation()]
        forces = {int(F.body_index): F for F in w.GetOutputPort("spatial_forces").Eval(ctx)}
        B_out = w.GetOutputPort("magnet_field").Eval(ctx).reshape(3, 3)
        total_f, total_t = np.zeros(3), np.zeros(3)
        for k, mag in enumerate(w.magnets):
            X = poses[int(mag.body_index)]
            p = X @ mag.p_BM
            m = X.rotation().matrix() @ mag.moment_B
            B = _magpy_B(src_m, src_p, [p])[0]
            np.testing.assert_allclose(B_out[k], B, rtol=1e-8)
            G = _magpy_grad(src_m, src_p, p)
            F = forces[int(mag.body_index)]
            assert np.allclose(F.p_BoBq_B, mag.p_BM)
            tau, f = F.F_Bq_W.rotational(), F.F_Bq_W.translational()
            np.testing.assert_allclose(tau, np.cross(m, B), rtol=1e-8, atol=1e-8 * np.linalg.norm(tau))
            np.testing.assert_allclose(f, G.T @ m, rtol=1e-5, atol=1e-5 * np.linalg.norm(f))
            total_f += f
            total_t += tau + np.cross(p, f)
        # the carried source's reaction: applied at its origin in body 4
        R = forces[4]
        q = poses[4] @ R.p_BoBq_B
        np.testing.assert_allclose(q, X_WS.translation(), atol=1e-15)
        # the fixed source is not a body: its share is what is left; remove it with magpylib
        f_fixed = np.zeros(3)
        t_fixed = np.zeros(3)
        for mag in w.magnets:
            X = poses[int(mag.body_index)]
            p = X @ mag.p_BM
            m = X.rotation().matrix() @ mag.moment_B
            B0 = _magpy_B(src_m[:1], src_p[:1], [p])[0]
            f0 = _magpy_grad(src_m[:1], src_p[:1], p).T @ m
            f_fixed += f0
            t_fixed += np.cross(m, B0) + np.cross(p, f0)
        lin = total_f - f_fixed + R.F_Bq_W.translational()
        ang = total_t - t_fixed + R.F_Bq_W.rotational() + np.cross(q, R.F_Bq_W.translational())
        scale_f = np.linalg.norm(R.F_Bq_W.translational())
        scale_t = np.linalg.norm(R.F_Bq_W.rotational()) + np.linalg.norm(q) * scale_f
        assert np.linalg.norm(lin) < 1e-5 * scale_f
        assert np.linalg.norm(ang) < 1e-5 * scale_t


def test_one_evaluation_per_input_change_shared_by_all_outputs():
    w = _wrench(True)
    calls = []
    orig = w._compute_scalar
    w._compute_scalar = lambda *a: calls.append(1) or orig(*a)
    rng = np.random.default_rng(5)
    ctx = _context(w, _poses(rng))
    for name in ("spatial_forces", "magnet_field", "magnet_gradient", "magnet_force", "magnet_torque"):
        w.GetOutputPort(name).Eval(ctx)
    w.GetOutputPort("spatial_forces").Eval(ctx)
    assert len(calls) == 1
    f0 = w.GetOutputPort("magnet_force").Eval(ctx).copy()
    w.get_command_input_port("coils").FixValue(ctx, np.array([4.0, -3.0]))  # a new command
    f1 = w.GetOutputPort("magnet_force").Eval(ctx)
    assert len(calls) == 2 and not np.allclose(f0, f1)
    w.get_input_port(0).FixValue(ctx, AbstractValue.Make(_poses(rng)))  # new poses
    w.GetOutputPort("spatial_forces").Eval(ctx)
    w.GetOutputPort("magnet_torque").Eval(ctx)
    assert len(calls) == 3
