"""Timing of the magnetic pose estimators: EKF update and warm-started LM solve, next to
scipy.optimize.least_squares(method="lm") on the same residual, Jacobian and warm start.

Scenario: magnet (0.1 A m^2) on a 20 mm-radius circle 0.1 m above a planar grid of 8 (2x4),
16 (4x4) or 64 (8x8) sensors spanning 0.3 m, 1 kHz sampling, 1e-7 T noise; plus a
sensor-on-robot case with 8 coils.  Goal: EKF update < 1 ms with 16 sensors (1 kHz).

Run:  python benchmarks/estimators.py [--samples 1000]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

from magdrake.analysis.crlb import magnet_crlb
from magdrake.models.tracking import (
    DipoleEkf,
    MagnetOnRobotModel,
    SensorArray,
    SensorOnRobotModel,
    SensorPoseEkf,
    dipole_prior,
    grid_positions,
    quaternion_angle,
    retract_quaternion,
    sensor_pose_prior,
    solve_magnet_pose,
    solve_sensor_pose,
    tangent_basis,
)

MAG, SIGMA, RATE = 0.1, 1e-7, 1000.0
TOL = dict(ftol=1e-10, xtol=1e-10, gtol=1e-10)


def trajectory(n, dt):
    t = np.arange(1, n + 1) * dt
    w = 2 * np.pi * 0.5  # 0.5 rev/s: 63 mm/s tangential speed
    p = np.column_stack([0.02 * np.cos(w * t), 0.02 * np.sin(w * t), np.full(n, 0.1)])
    m = np.column_stack([0.3 * np.cos(w * t), 0.3 * np.sin(w * t), np.ones(n)])
    return t, p, m / np.linalg.norm(m, axis=1)[:, None]


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def scipy_lm(model, z, w, p0, m0):
    """least_squares(method='lm') on [p, delta] with the chart m(delta) = normalize(m0 + E0 delta)
    (the same whitened residual and analytic Jacobian as our solver)."""
    E0 = tangent_basis(m0)

    def m_of(x):
        v = m0 + E0 @ x[3:]
        return v, np.linalg.norm(v)

    def fun(x):
        v, nv = m_of(x)
        return (model._eval(x[:3], v / nv, False)[0] - z) * w

    def jac(x):
        v, nv = m_of(x)
        mh = v / nv
        _, Jp, Jm = model._eval(x[:3], mh)
        dm = (np.eye(3) - np.outer(mh, mh)) @ E0 / nv
        return np.column_stack([Jp, Jm @ dm]) * w[:, None]

    sol = least_squares(fun, np.r_[p0, 0.0, 0.0], jac=jac, method="lm", **TOL)
    v, nv = m_of(sol.x)
    return sol.x[:3], v / nv, sol.nfev


def bench_magnet(n_side, n_samples):
    nx, ny = n_side
    S = grid_positions(nx, ny, (0.3 / (nx - 1), 0.3 / (ny - 1)))
    n = S.shape[0]
    dt = 1.0 / RATE
    t, P, M = trajectory(n_samples, dt)
    model = MagnetOnRobotModel(S, MAG)
    arr = SensorArray(S, noise_std=SIGMA, sample_rate=RATE, seed=1)
    Z = [arr.read(model.world_field(p, m))[0] for p, m in zip(P, M)]
    w = np.full(3 * n, 1.0 / SIGMA)

    x0, P0 = dipole_prior(P[0] + 0.003, M[0], position_std=0.005, velocity_std=0.1, direction_std=0.1)
    ekf = DipoleEkf(S, MAG, x0, P0, noise_std=SIGMA, sigma_a=5.0, sigma_omega=5.0)
    te, ee = [], []
    for k in range(n_samples):
        r, dtk = timed(ekf.step, Z[k], t[k])
        te.append(dtk)
        ee.append(np.linalg.norm(r.position - P[k]))

    tl, el, its, ts, its_s, dif = [], [], [], [], [], []
    p_l, m_l = P[0] + 0.003, M[0]
    p_s, m_s = p_l.copy(), m_l.copy()
    for k in range(n_samples):
        res, dtk = timed(solve_magnet_pose, model, Z[k], p_l, m_l, noise_std=SIGMA, **TOL)
        p_l, m_l = res.position, res.orientation
        tl.append(dtk)
        its.append(res.iterations)
        el.append(np.linalg.norm(p_l - P[k]))
        (p_s, m_s, nfev), dtk = timed(scipy_lm, model, Z[k].ravel(), w, p_s, m_s)
        ts.append(dtk)
        its_s.append(nfev)
        dif.append(np.linalg.norm(p_s - p_l))
    burn = min(200, n_samples // 4)
    crlb = magnet_crlb(P[burn:], M[burn:], MAG, S, SIGMA).position_rms
    return dict(
        case=f"magnet, {n} sensors", ekf_us=1e6 * np.median(te), ekf_p99=1e6 * np.percentile(te, 99),
        lm_us=1e6 * np.median(tl), lm_p99=1e6 * np.percentile(tl, 99), lm_it=np.mean(its),
        sp_us=1e6 * np.median(ts), sp_nfev=np.mean(its_s), diff=np.max(dif),
        ekf_rms=np.sqrt(np.mean(np.square(ee[burn:]))), lm_rms=np.sqrt(np.mean(np.square(el[burn:]))),
        crlb=np.sqrt(np.mean(crlb**2)),
    )


def bench_sensor(n_samples):
    C = np.array([[-0.15, -0.1, 0.0], [0.15, -0.1, 0.0], [-0.15, 0.1, 0.0], [0.15, 0.1, 0.0],
                  [0.0, -0.18, 0.02], [0.0, 0.18, 0.02], [-0.2, 0.0, 0.03], [0.2, 0.0, 0.03]])
    Mc = 0.5 * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1],
                         [1, -1, 1], [-1, 1, 1]], float)
    Mc /= np.linalg.norm(Mc, axis=1)[:, None] / 0.5
    model = SensorOnRobotModel(C, Mc)
    rng = np.random.default_rng(2)
    dt = 1.0 / RATE
    t, P, _ = trajectory(n_samples, dt)
    Q = np.array([retract_quaternion([1.0, 0, 0, 0], [0.2 * np.sin(2 * np.pi * tk), 0.1, 0.5 * tk]) for tk in t])
    Z = [model.measure(p, q) + SIGMA * rng.standard_normal(24) for p, q in zip(P, Q)]
    x0, P0 = sensor_pose_prior(P[0] + 0.003, Q[0], position_std=0.005, velocity_std=0.1, angle_std=0.1)
    ekf = SensorPoseEkf(C, Mc, x0, P0, noise_std=SIGMA, sigma_a=5.0, sigma_omega=5.0)
    te, tl, its, el = [], [], [], []
    for k in range(n_samples):
        _, dtk = timed(ekf.step, Z[k], t[k])
        te.append(dtk)
    p_l, q_l = P[0] + 0.003, Q[0]
    for k in range(n_samples):
        res, dtk = timed(solve_sensor_pose, model, Z[k], p_l, q_l, noise_std=SIGMA, **TOL)
        p_l, q_l = res.position, res.orientation
        tl.append(dtk)
        its.append(res.iterations)
        el.append(quaternion_angle(q_l, Q[k]))
    return dict(case="sensor on robot, 8 coils", ekf_us=1e6 * np.median(te),
                ekf_p99=1e6 * np.percentile(te, 99), lm_us=1e6 * np.median(tl),
                lm_p99=1e6 * np.percentile(tl, 99), lm_it=np.mean(its))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1000, help="samples per case (1 kHz)")
    args = ap.parse_args()
    rows = [bench_magnet(s, args.samples) for s in [(4, 2), (4, 4), (8, 8)]]
    print("| case | EKF update median / p99 (us) | LM solve median / p99 (us), iters | "
          "scipy lm median (us), nfev | max |p_LM - p_scipy| (m) | EKF / LM / CRLB pos RMS (mm) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['ekf_us']:.0f} / {r['ekf_p99']:.0f} | {r['lm_us']:.0f} / "
              f"{r['lm_p99']:.0f}, {r['lm_it']:.1f} | {r['sp_us']:.0f}, {r['sp_nfev']:.1f} | "
              f"{r['diff']:.1e} | {1e3 * r['ekf_rms']:.3f} / {1e3 * r['lm_rms']:.3f} / {1e3 * r['crlb']:.3f} |")
    s = bench_sensor(args.samples)
    print(f"| {s['case']} | {s['ekf_us']:.0f} / {s['ekf_p99']:.0f} | {s['lm_us']:.0f} / "
          f"{s['lm_p99']:.0f}, {s['lm_it']:.1f} | - | - | - |")
    r16 = rows[1]
    verdict = "meets" if r16["ekf_us"] < 1000 else "MISSES"
    print(f"\nEKF update with 16 sensors: {r16['ekf_us']:.0f} us median -> {verdict} the 1 kHz goal (< 1 ms)")


if __name__ == "__main__":
    main()
