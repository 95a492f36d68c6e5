"""FEM tissue (Drake DeformableModel) against independent references (issue 18).

* Hertz: a rigid sphere (R 10 mm, weight 1 N) on an E = 0.1 MPa block; the depth approaches the
  closed form F = 4/3 E/(1 - nu^2) sqrt(R) d^(3/2) as the graded mesh is refined (three
  resolutions here, finer ones in benchmarks/deformable.py, figures in docs/deformable.md).
* Euler-Bernoulli: the tip sag of a clamped 100 x 10 x 10 mm beam under its own weight,
  q L^4 / (8 E I), at two resolutions.
* Mesh tools: volumes, conformity, refinement, patch resampling (Drake-free).
"""
import numpy as np
import pytest

from magdrake.analysis.deformable_validation import (cantilever_sag, euler_bernoulli_cantilever_tip, hertz_depth,
                                                     sphere_indentation)
from magdrake.models.fem_mesh import (box_tet_mesh, refine_tets, refine_to_count, select_patch, surface_faces,
                                      tet_volumes, wall_patch_mesh)


# ----------------------------------------------------------------------------- meshes (no Drake)
def test_box_mesh_is_conforming_and_positively_oriented():
    for mirror in (True, False):
        v, t = box_tet_mesh([0.02, 0.03, 0.01], (3, 4, 2), mirror=mirror, focus=(0.0, 0.0, 0.01), ratio=3.0)
        vol = tet_volumes(v, t)
        assert len(t) == 6 * 3 * 4 * 2 and vol.min() > 0
        assert vol.sum() == pytest.approx(0.02 * 0.03 * 0.01, rel=1e-12)
        # conforming: the boundary is exactly the 2 triangles per face square of the box
        assert len(surface_faces(t)) == 2 * 2 * (3 * 4 + 4 * 2 + 3 * 2)


def test_refinement_splits_each_tet_in_eight_and_keeps_the_volume():
    v, t = box_tet_mesh([1.0, 1.0, 1.0], (2, 2, 2))
    v2, t2 = refine_tets(v, t)
    assert len(t2) == 8 * len(t) and tet_volumes(v2, t2).min() > 0
    assert tet_volumes(v2, t2).sum() == pytest.approx(1.0, rel=1e-12)
    assert len(surface_faces(t2)) == 4 * len(surface_faces(t))
    v3, t3 = refine_to_count(v, t, 3000)
    assert len(t3) == 48 * 64  # 48 -> 384 -> 3072 is nearest 3000 on a log scale
    vp, tp, keep = select_patch(v2, t2, [0.5, 0.5, 0.5], 0.3)
    assert 0 < len(tp) < len(t2) and tp.max() == len(vp) - 1


def test_wall_patch_follows_a_curved_wall_and_meets_the_target_count():
    # The inside of a cylinder of radius 40 mm (axis x): the patch's inner face lies on it and its
    # outer face 4 mm farther out.
    th = np.linspace(0, 2 * np.pi, 97)[:-1]
    xs = np.linspace(-0.06, 0.06, 25)
    V = np.array([[x, 0.04 * np.sin(a), 0.04 * np.cos(a)] for x in xs for a in th])
    F = []
    n = len(th)
    for i in range(len(xs) - 1):
        for j in range(n):
            a, b, c, d = i * n + j, i * n + (j + 1) % n, (i + 1) * n + j, (i + 1) * n + (j + 1) % n
            F += [[a, b, d], [a, d, c]]
    v, t, g = wall_patch_mesh(V, np.array(F), [0, 0, 0.035], [0, 0, 1], half_size=(0.03, 0.02), thickness=0.004,
                              target_elements=800, layers=2)
    assert 0.75 * 800 < len(t) < 1.25 * 800 and tet_volumes(v, t).min() > 0
    r = np.hypot(v[:, 1], v[:, 2])
    assert np.allclose(r[g[:, 2] == 0], 0.04, atol=2e-4)   # on the faceted cylinder
    assert np.allclose(r[g[:, 2] == 2], 0.044, atol=3e-4)
    with pytest.raises(ValueError, match="no wall surface"):
        wall_patch_mesh(V, np.array(F), [0, 0, 0], [0, 0, 1], half_size=(0.2, 0.02), thickness=0.004,
                        target_elements=100)


# ----------------------------------------------------------------------------- Hertz
def test_sphere_indentation_converges_towards_hertz():
    """nu = 0.45, linear corotated, graded block 60 x 60 x 30 mm: the depth error decreases with
    every refinement (648, 1536, 3000 tets: 37 %, 25 %, 21 % of the Hertz depth missing, drake 1.51);
    the contact force equals the sphere's weight (static equilibrium)."""
    ref = hertz_depth(1.0, 0.01, 1e5, 0.45)
    errs = []
    for cells in [(6, 6, 3), (8, 8, 4), (10, 10, 5)]:
        m = sphere_indentation(cells, poisson_ratio=0.45, duration=0.2)
        assert abs(m.extra["velocity"]) < 1e-4, "not at rest"
        assert m.extra["contact_force"][2] == pytest.approx(1.0, rel=1e-3)  # the weight, N
        errs.append(1.0 - m.value / ref)
    assert all(e > 0 for e in errs), errs          # linear tets are too stiff, never too soft
    assert errs[0] > errs[1] > errs[2], errs       # converging
    assert errs[2] < 0.25, errs


# ----------------------------------------------------------------------------- Euler-Bernoulli
def test_cantilever_sag_converges_towards_euler_bernoulli():
    """Tip sag of a clamped beam under gravity (E 10 MPa, nu 0.3, 1000 kg/m^3): 480 and 3840 tets
    give 61 % and 86 % of q L^4 / 8 E I (shear locking of linear tets in bending); the error more
    than halves per halving of the element size.  (Timoshenko shear adds ~1 % at L/h = 10.)"""
    ref = euler_bernoulli_cantilever_tip(1000.0, 9.81, 0.1, 0.01, 0.01, 1e7)
    coarse = cantilever_sag((20, 2, 2))
    fine = cantilever_sag((40, 4, 4))
    assert coarse.extra["change_last_steps"] < 1e-3 * ref and fine.extra["change_last_steps"] < 1e-3 * ref
    e0, e1 = 1 - coarse.value / ref, 1 - fine.value / ref
    assert 0 < e1 < 0.5 * e0, (e0, e1)
    assert e1 < 0.2, e1


# ----------------------------------------------------------------------------- strain read-out
def test_principal_strain_closed_form_matches_numpy_and_a_uniform_field():
    from magdrake.plant.deformable_tissue import max_abs_symmetric_eigenvalue, max_principal_strain

    rng = np.random.default_rng(3)
    A = rng.normal(size=(500, 3, 3))
    A = 0.5 * (A + np.transpose(A, (0, 2, 1)))
    A[0] = 2.0 * np.eye(3)                                # triple eigenvalue (p = 0)
    A[1] = 0.0
    A[2] = np.diag([1e-4, 1e-4, -3e-4])                   # double eigenvalue, small strains
    ref = np.abs(np.linalg.eigvalsh(A)).max(axis=1)       # numpy (LAPACK) as the reference
    np.testing.assert_allclose(max_abs_symmetric_eigenvalue(A), ref, rtol=1e-9, atol=1e-15)
    # u = H x, a homogeneous deformation: every tet's strain is sym(H)
    v, t = box_tet_mesh([0.02, 0.01, 0.005], (3, 2, 2))
    H = np.array([[1e-3, 4e-4, 0.0], [0.0, -2e-3, 1e-4], [3e-4, 0.0, 5e-4]])
    e = max_principal_strain(v, t, v @ H.T)
    np.testing.assert_allclose(e, np.abs(np.linalg.eigvalsh(0.5 * (H + H.T))).max(), rtol=1e-9)


# ----------------------------------------------------------------------------- FEM against hydroelastic
def test_capsule_on_the_same_slab_fem_and_hydroelastic_carry_its_weight():
    """The scenario's slab (60 x 40 x 6 mm, 648 tets, 5 ms step) as FEM and as magdrake's static
    compliant hydroelastic wall: both carry m g - B at the end (the static wall within 1 %; the FEM
    one within 2 %, the bound of every logged step in the scenario test: the capsule rocks on the
    faceted surface); the FEM wall moves, the static one does not, and the capsule rests on both
    (figures: benchmarks/deformable.py --part compare)."""
    from magdrake.analysis.deformable_validation import capsule_on_wall

    ref = 0.0086 * 9.81 - 0.0148
    fem = capsule_on_wall((9, 6, 2), dt=0.005, duration=0.6, robot_modulus=1e7)
    hyd = capsule_on_wall((9, 6, 2), dt=0.005, duration=0.6, wall="hydroelastic")
    assert fem.value == pytest.approx(ref, rel=0.02) and hyd.value == pytest.approx(ref, rel=0.01)
    assert fem.extra["speed"] < 2e-3 and hyd.extra["speed"] < 2e-3
    assert fem.num_elements == 648 and fem.extra["max_displacement"] > 1e-6 and hyd.extra["max_displacement"] == 0
    assert 0 < fem.extra["depth"] < 1e-3 and 0 < hyd.extra["depth"] < 1e-3
