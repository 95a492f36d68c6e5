"""Issue 16 speed changes of the stomach scenarios that must not change any result.

* PermanentMagnetAllocation's ramp outputs come from per-arm slices precomputed in its immutable
  state: bitwise the old formula q_prev + w (q_cmd - q_prev), (q_cmd - q_prev) / T.
* That state is shared by Context copies (``__deepcopy__`` returns it): a run, a reset and a
  rerun of a case III diagram with two arms (robot-side contact) give identical logs and events.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from magdrake.builders.simulation import build_simulation
from magdrake.systems.magnet_allocation import _AllocState


def _old_desired(s, k, w, period):
    sl = slice(6 * k, 6 * k + 6)
    out = np.zeros(12)
    dq = s.dq[sl]
    out[:6] = s.q_prev[sl] + w * dq
    if w < 1.0:
        out[6:] = dq / period
    return out


def _new_desired(s, k, w, period):
    if w >= 1.0:
        return s.arm_end[k]
    dq = s.arm_dq[k]
    return np.concatenate([s.arm_q_prev[k] + w * dq, dq / period])


def test_ramp_slices_are_bitwise_the_old_formula():
    rng = np.random.default_rng(7)
    for _ in range(50):
        q_prev, q_cmd = rng.normal(size=12), rng.normal(size=12)
        s = _AllocState(q_prev, q_cmd, 0.0, None, (False, False))
        for w in (0.0, 0.1, 0.3333333333333333, 0.9999, 1.0):
            for k in (0, 1):
                assert np.array_equal(_new_desired(s, k, w, 0.02), _old_desired(s, k, w, 0.02))
    assert copy.deepcopy(s) is s  # immutable: Context copies share it


def test_case3_run_reset_run_is_identical(tmp_path):
    from test_context_reuse import _run, _scenario

    sim = build_simulation(_scenario("case3_dual_arm_tracking", 0.3), tmp_path)
    simulator = Simulator(sim.diagram)
    d1, e1, m1 = _run(sim, simulator)
    d2, e2, _ = _run(sim, simulator, duration=0.15)
    d3, e3, m3 = _run(sim, simulator)
    assert len(d1) > 10 and 0 < len(d2) < len(d1)
    assert np.array_equal(d2[:-1], d1[:len(d2) - 1], equal_nan=True)
    assert np.array_equal(d1, d3, equal_nan=True)
    assert e1 == e3
    assert repr(m1) == repr(m3)
