"""Tests for magdrake.models.trajectory (constant-speed waypoint paths and presets)."""
import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from magdrake.models.trajectory import PathTrajectory, raster, square, square_wave


def _circle_waypoints(R, n):
    a = np.linspace(0.0, 2 * np.pi, n)
    return np.c_[R * np.cos(a), R * np.sin(a), np.zeros(n)]


# ---------------------------------------------------------------------------- polyline (degree 1)

def test_square_polyline_corners_exact_and_constant_speed():
    spec = square(center=[0.0, 0.0, 0.1], side=0.02, plane="xy")
    tr = spec.trajectory(speed=0.005, start_time=1.0)
    assert tr.degree == 1
    assert tr.total_length == pytest.approx(0.08, rel=1e-14)
    assert tr.duration == pytest.approx(16.0, rel=1e-14)
    # corner k is reached at t0 + k * side / v, exactly
    for k, corner in enumerate(spec.waypoints):
        p, _, _ = tr.evaluate(1.0 + k * 0.02 / 0.005)
        np.testing.assert_allclose(p, corner, atol=1e-15)
    # velocity magnitude is the speed while moving; finite differences of position agree
    t = np.linspace(1.0, 17.0, 3201)[:-1]
    p, v, _ = tr.evaluate(t)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.005, rtol=1e-12)
    dt = t[1] - t[0]
    fd = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    inside = np.ones(fd.size, bool)
    corner_times = 1.0 + np.arange(5) * 4.0
    for tc in corner_times:  # chords across a corner are shorter than the arc
        inside &= ~((t[:-1] < tc) & (t[1:] > tc))
    np.testing.assert_allclose(fd[inside], 0.005, rtol=1e-9)
    # midpoint of the first side
    p, v, _ = tr.evaluate(1.0 + 2.0)
    np.testing.assert_allclose(p, [0.0, -0.01, 0.1], atol=1e-15)
    np.testing.assert_allclose(v, [0.005, 0.0, 0.0], atol=1e-15)


def test_hold_before_start_and_after_end():
    W = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.02, 0.0], [0.03, 0.02, 0.01]], float)
    for degree in (1, 3):
        tr = PathTrajectory(W, None, 0.01, start_time=2.0, degree=degree)
        p, v, h = tr.evaluate(-5.0)
        np.testing.assert_allclose(p, W[0], atol=1e-14)
        np.testing.assert_array_equal(v, 0.0)
        for t in (tr.end_time, tr.end_time + 1e-9, tr.end_time + 1e6):
            p, v, h = tr.evaluate(t)
            np.testing.assert_allclose(p, W[-1], atol=1e-12)
            np.testing.assert_array_equal(v, 0.0)
            assert np.linalg.norm(h) == pytest.approx(1.0)
        # vectorised, including times far outside
        P, V, H = tr(np.array([-1.0, 2.0, 2.5, 1e9]))
        assert P.shape == V.shape == H.shape == (4, 3)
        np.testing.assert_allclose(P[-1], W[-1], atol=1e-12)


# ---------------------------------------------------------------------------- splines (degree 3)

def test_cubic_spline_circle_arclength_and_constant_speed():
    R = 0.05
    W = _circle_waypoints(R, 25)
    tr = PathTrajectory(W, None, speed=0.02, degree=3)
    # an interpolating cubic through 25 circle points approximates the circle length closely
    assert tr.total_length == pytest.approx(2 * np.pi * R, rel=1e-5)
    # passes through the waypoints at their arc lengths
    np.testing.assert_allclose(tr.position_at_arclength(tr.waypoint_arclengths), W, atol=1e-12)
    # constant speed: equal time steps give equal arc increments; chords ~ speed*dt
    t = np.linspace(0.0, tr.duration, 4001)
    p, v, _ = tr.evaluate(t)
    dt = t[1] - t[0]
    chord = np.linalg.norm(np.diff(p, axis=0), axis=1)
    # chord of a circle arc of length s: 2R sin(s / 2R) (the path is ~ the circle)
    s = 0.02 * dt
    np.testing.assert_allclose(chord, 2 * R * np.sin(s / (2 * R)), rtol=2e-4)
    np.testing.assert_allclose(np.linalg.norm(v[:-1], axis=1), 0.02, rtol=1e-12)
    # velocity matches the finite-difference derivative of the position
    fd = (p[2:] - p[:-2]) / (2 * dt)
    np.testing.assert_allclose(fd, v[1:-1], atol=0.02 * 1e-4)
    # independent arc-length map: the same chord-length cubic, sampled as a 200k-point polyline
    u_k = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
    curve = make_interp_spline(u_k / u_k[-1], W, k=3)
    u = np.linspace(0, 1, 200001)
    s_ref = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(curve(u), axis=0), axis=1))])
    assert tr.total_length == pytest.approx(s_ref[-1], rel=1e-9)
    p_ref = curve(np.interp(0.02 * t, s_ref, u))
    np.testing.assert_allclose(p, p_ref, atol=1e-9)


def test_arclength_of_a_straight_cubic_is_exact():
    # collinear, unevenly spaced points: the cubic is the straight line, L = end-to-end distance
    W = np.array([[0, 0, 0], [0.001, 0.002, 0.002], [0.004, 0.008, 0.008], [0.01, 0.02, 0.02]], float)
    tr = PathTrajectory(W, None, speed=0.01, degree=3)
    assert tr.total_length == pytest.approx(0.03, rel=1e-12)
    p, _, h = tr.evaluate(1.5)
    np.testing.assert_allclose(p, [0.005, 0.01, 0.01], atol=1e-12)
    np.testing.assert_allclose(h, [1 / 3, 2 / 3, 2 / 3], atol=1e-12)


# ---------------------------------------------------------------------------- headings

def test_heading_modes():
    W = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0]], float)
    H = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    seg = PathTrajectory(W, H, 0.01, degree=1, heading_mode="segment")
    np.testing.assert_allclose(seg.evaluate(0.5)[2], H[0])
    np.testing.assert_allclose(seg.evaluate(1.0)[2], H[1])  # at the vertex: next segment's heading
    np.testing.assert_allclose(seg.evaluate(1.5)[2], H[1])
    np.testing.assert_allclose(seg.evaluate(10.0)[2], H[2])  # after the end: last heading
    interp = PathTrajectory(W, H, 0.01, degree=1, heading_mode="interpolate")
    # half-way along segment 0: slerp at 45 deg; quarter: 22.5 deg
    np.testing.assert_allclose(interp.evaluate(0.5)[2], [np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-12)
    np.testing.assert_allclose(interp.evaluate(0.25)[2], [np.cos(np.pi / 8), np.sin(np.pi / 8), 0], atol=1e-12)
    np.testing.assert_allclose(interp.evaluate(1.5)[2], [0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    tan = PathTrajectory(W, None, 0.01, degree=1)
    assert tan.heading_mode == "path_tangent"
    np.testing.assert_allclose(tan.evaluate(0.3)[2], [1, 0, 0])
    np.testing.assert_allclose(tan.evaluate(1.3)[2], [0, 1, 0])
    const = PathTrajectory(W, [0, 0, 2.0], 0.01, degree=1)
    np.testing.assert_allclose(const.evaluate(np.array([0.0, 1.7]))[2], [[0, 0, 1], [0, 0, 1]])


def test_antipodal_headings_interpolate_through_a_perpendicular():
    W = np.array([[0, 0, 0], [0.01, 0, 0]], float)
    H = np.array([[0, 0, 1], [0, 0, -1]], float)
    tr = PathTrajectory(W, H, 0.01, degree=1, heading_mode="interpolate")
    _, _, h = tr.evaluate(np.linspace(0, 1, 11))
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(h[5] @ [0, 0, 1], 0.0, atol=1e-12)
    ang = np.arccos(np.clip(h @ [0, 0, 1], -1, 1))
    np.testing.assert_allclose(ang, np.linspace(0, np.pi, 11), atol=1e-9)


# ---------------------------------------------------------------------------- presets

def test_square_orientation_start_corner_and_plane_normal():
    ccw = square([0, 0, 0], 1.0, "xy", start_corner=0)
    assert ccw.waypoints.shape == (5, 3)
    np.testing.assert_allclose(ccw.waypoints[0], ccw.waypoints[-1])
    np.testing.assert_allclose(ccw.waypoints[0], [-0.5, -0.5, 0])
    edges = np.diff(ccw.waypoints, axis=0)
    np.testing.assert_allclose(np.linalg.norm(edges, axis=1), 1.0)
    turns = np.cross(edges[:-1], edges[1:])
    np.testing.assert_allclose(turns[:, 2], 1.0)  # counter-clockwise about +z
    cw = square([0, 0, 0], 1.0, "xy", start_corner=2, clockwise=True)
    np.testing.assert_allclose(cw.waypoints[0], [0.5, 0.5, 0])
    turns = np.cross(np.diff(cw.waypoints, axis=0)[:-1], np.diff(cw.waypoints, axis=0)[1:])
    np.testing.assert_allclose(turns[:, 2], -1.0)
    # segment headings: direction of travel, 90 deg turns
    np.testing.assert_allclose(ccw.headings[:4], edges)
    n = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)
    tilted = square([0.1, 0.2, 0.3], 0.02, plane=n)
    np.testing.assert_allclose((tilted.waypoints - [0.1, 0.2, 0.3]) @ n, 0.0, atol=1e-15)
    e = np.diff(tilted.waypoints, axis=0)
    np.testing.assert_allclose(np.cross(e[:-1], e[1:]) / 0.02**2, np.tile(n, (3, 1)), atol=1e-12)


def test_raster_and_square_wave():
    r = raster([0, 0, 0], width=0.04, height=0.02, n_lines=3)
    np.testing.assert_allclose(r.waypoints, [[-0.02, -0.01, 0], [0.02, -0.01, 0], [0.02, 0, 0], [-0.02, 0, 0],
                                             [-0.02, 0.01, 0], [0.02, 0.01, 0]], atol=1e-15)
    tr = r.trajectory(speed=0.01)
    assert tr.total_length == pytest.approx(3 * 0.04 + 2 * 0.01, rel=1e-14)
    sw = square_wave([0, 0, 0], 0.01, n_periods=2, axis="x", lateral="y")
    assert sw.waypoints.shape == (9, 3)
    e = np.diff(sw.waypoints, axis=0)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 0.01)
    np.testing.assert_allclose(np.einsum("ij,ij->i", e[:-1], e[1:]), 0.0, atol=1e-18)  # 90 deg turns
    np.testing.assert_allclose(sw.waypoints[-1], [0.04, 0, 0], atol=1e-15)
    tr = sw.trajectory(speed=0.01)
    np.testing.assert_allclose(tr.evaluate(0.5)[2], [0, 1, 0])  # heading = direction of travel
    np.testing.assert_allclose(tr.evaluate(1.5)[2], [1, 0, 0])
    np.testing.assert_allclose(tr.evaluate(2.5)[2], [0, -1, 0])


# ---------------------------------------------------------------------------- validation

@pytest.mark.parametrize("kwargs, match", [
    (dict(waypoints=np.zeros((1, 3)), speed=1.0), "waypoints"),
    (dict(waypoints=np.zeros((3, 2)), speed=1.0), "waypoints"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=0.0), "speed"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=None), "speed"),
    (dict(waypoints=[[0, 0, 0], [0, 0, 0], [1, 0, 0]], speed=1.0), "repeat"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=1.0, headings=np.ones((3, 3))), "headings"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=1.0, headings=[0, 0, 0]), "headings"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=1.0, heading_mode="spin"), "heading_mode"),
    (dict(waypoints=[[0, 0, 0], [1, 0, 0]], speed=1.0, heading_mode="segment"), "headings"),
])
def test_validation_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PathTrajectory(**kwargs)
