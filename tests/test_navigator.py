"""The navigator's planning and retry logic (magdrake.models.navigation) on a small anatomy.

The tip motion here is a fake kinematic model written for this test, not magdrake's rod: the
tip advances along its heading by the insertion increment, the heading turns towards the
commanded field direction at a bounded rate (rad/s) and within a bending bound from the entry
axis, and the lumen wall (tubes around the centerline) projects the tip back inside and
kills the advance into it (a stall).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from magdrake.models.navigation import (
    DEFAULT_STRATEGIES,
    LumenBranch,
    Navigator,
    Strategy,
    plan_to_target,
)

R_TRUNK, R_CHILD = 0.004, 0.003


def y_anatomy(child_angle_deg=45.0):
    """Trunk down -z for 40 mm from the origin, two children at +-angle in the x-z plane."""
    z = np.linspace(0, -0.04, 41)
    trunk = np.column_stack([0 * z, 0 * z, z])
    a = math.radians(child_angle_deg)
    s = np.linspace(0, 0.03, 31)[:, None]
    right = trunk[-1] + s * np.array([math.sin(a), 0, -math.cos(a)])
    left = trunk[-1] + s * np.array([-math.sin(a), 0, -math.cos(a)])
    return [LumenBranch(0, -1, 0, trunk, np.full(41, R_TRUNK)),
            LumenBranch(1, 0, 40, right, np.full(31, R_CHILD)),
            LumenBranch(2, 0, 40, left, np.full(31, R_CHILD))]


class FakeTip:
    """Tip that moves along the centerline graph (the wall guides it): the insertion increment
    dq moves it by dq cos(angle(h, branch tangent)) along its branch; it stalls (no progress)
    when that angle exceeds 60 deg. At the end of the trunk it enters the child most aligned
    with its heading, or stalls on the carina if even that one is more than 40 deg off. The
    heading turns towards the field direction at <= ``omega`` rad/s within ``bend_max_deg`` of
    the entry axis (the bending bound)."""

    def __init__(self, branches, omega=3.0, bend_max_deg=90.0, stuck=False, tilt_deg=0.0, apex_lean_deg=None,
                 q_max=math.inf):
        self.q_max = q_max  # the drive's own stop
        self.apex_lean = None if apex_lean_deg is None else math.sin(math.radians(apex_lean_deg))
        self.br = {b.id: b for b in branches}
        self.b, self.arc = 0, 0.005
        a = math.radians(tilt_deg)
        self.h = np.array([-math.sin(a), 0.0, -math.cos(a)])
        self.q = 0.0
        self.omega, self.bend_max, self.stuck = omega, math.radians(bend_max_deg), stuck
        self.axis = np.array([0.0, 0.0, -1.0])

    def _tan(self, b):
        p = self.br[b].points
        return (p[-1] - p[0]) / np.linalg.norm(p[-1] - p[0])

    def _len(self, b):
        p = self.br[b].points
        return float(np.linalg.norm(p[-1] - p[0]))

    @property
    def p(self):
        return self.br[self.b].points[0] + self.arc * self._tan(self.b)

    def advance(self, v, d, dt):
        d = np.asarray(d, float) / np.linalg.norm(d)
        ang = math.acos(np.clip(self.h @ d, -1, 1))
        if ang > 1e-9:
            step = min(ang, self.omega * dt)
            w = d - (d @ self.h) * self.h
            h = math.cos(step) * self.h + math.sin(step) * w / np.linalg.norm(w)
            if math.acos(np.clip(h @ self.axis, -1, 1)) <= self.bend_max:
                self.h = h / np.linalg.norm(h)
        dq = min(v * dt, self.q_max - self.q)
        self.q = max(0.0, self.q + dq)
        if self.stuck:
            return
        if dq < 0:  # retraction: back along the branch, into the parent at its start
            self.arc += dq
            if self.arc < 0 and self.b != 0:
                self.arc += self._len(0)
                self.b = 0
            self.arc = max(self.arc, 0.0)
            return
        c = float(self.h @ self._tan(self.b))
        if c < math.cos(math.radians(60)):
            return  # pushing into the wall
        self.arc += dq * c
        if self.b == 0 and self.arc > self._len(0):
            kids = [k for k in self.br if self.br[k].parent == 0]
            best = max(kids, key=lambda k: self.h @ self._tan(k))
            if self.h @ self._tan(best) < math.cos(math.radians(40)):
                self.arc = self._len(0)  # stuck on the carina
                return
            if self.apex_lean is not None:  # jams on the apex unless it leans to the child's far side
                tc, ts = self._tan(best), np.mean([self._tan(k) for k in kids if k != best], axis=0)
                away = -(ts - (ts @ tc) * tc)
                if self.h @ (away / np.linalg.norm(away)) < self.apex_lean:
                    self.arc = self._len(0)
                    return
            self.arc -= self._len(0)
            self.b = best
        self.arc = min(self.arc, self._len(self.b))


def make_nav(branches, targets, **kw):
    plans = [plan_to_target(branches, name, pos, bid) for name, pos, bid in targets]
    args = dict(axis=[0, 0, -1], speed=0.01, retract_speed=0.02, radius=0.003, home=0.0,
                max_insertion=0.2, field_magnitude=0.003, max_tries=3, stall_length=0.005, timeout=20.0)
    args.update(kw)
    return Navigator(plans, branches, **args)


def run(nav, tip, t_end=60.0, dt=0.01, field_scale=1.0):
    mem = nav.initial_memory()
    t, cmds = 0.0, []
    while t < t_end and mem["phase"] != "done":
        v, d = nav.step(mem, t, tip.p, tip.h, tip.q, b_tip=field_scale * nav.field_magnitude * np.asarray(d0(tip)))
        cmds.append(v)
        tip.advance(v, d, dt)
        t += dt
    return mem, np.array(cmds)


def d0(tip):
    return tip.h


RIGHT = np.array([math.sin(math.radians(45)), 0, -math.cos(math.radians(45))])
TARGET_R = ("right", np.array([0, 0, -0.04]) + 0.025 * RIGHT, 1)
TARGET_L = ("left", np.array([0, 0, -0.04]) + 0.025 * RIGHT * [-1, 1, 1], 2)


def test_plan_follows_the_branch_chain_with_its_carina():
    br = y_anatomy()
    plan = plan_to_target(br, *TARGET_R)
    assert plan.chain == (0, 1)
    assert plan.carinas == pytest.approx((0.04,))
    assert np.allclose(plan.path[-1], TARGET_R[1])
    assert plan.s[-1] == pytest.approx(0.04 + 0.025, abs=1e-9)
    assert plan.bending_deg == pytest.approx(45.0, abs=1e-6)
    with pytest.raises(ValueError, match="branch 7"):
        plan_to_target(br, "x", [0, 0, 0], 7)


def test_reaches_both_children_first_try_with_an_able_tip():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R, TARGET_L])
    mem, cmds = run(nav, FakeTip(br, omega=3.0))
    rep = nav.report(mem)
    assert [r["reached"] for r in rep] == [True, True]
    assert [r["tries"] for r in rep] == [1, 1]
    assert all(r["closest_approach_m"] <= 0.003 for r in rep)
    assert np.max(np.abs(cmds)) <= 0.02 + 1e-12  # within the drive's speeds
    assert rep[0]["max_bending_deg"] > 30.0


def test_a_failed_try_retracts_behind_the_carina_and_the_slower_retry_succeeds():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R])
    tip = FakeTip(br, omega=0.05)  # too slow a turn for full speed; enough when slower and earlier
    mem, cmds = run(nav, tip)
    r = nav.report(mem)[0]
    assert r["reached"] and r["tries"] >= 2
    assert r["failures"][0][2] == DEFAULT_STRATEGIES[0].name
    assert any("failed" in text for _, text in mem["events"])
    assert (cmds < 0).any()  # it retracted before the retry


def test_gives_up_after_bounded_tries_and_names_the_bending_bound():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R], max_tries=3)
    mem, _ = run(nav, FakeTip(br, omega=3.0, bend_max_deg=4.0))
    r = nav.report(mem)[0]
    assert not r["reached"] and r["tries"] == 3
    assert r["limit"] == "bending bound"
    assert r["closest_approach_m"] > 0.003


def test_names_field_authority_when_the_field_falls_short():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R], max_tries=2)
    mem, _ = run(nav, FakeTip(br, omega=3.0, bend_max_deg=4.0), field_scale=0.5)
    r = nav.report(mem)[0]
    assert not r["reached"] and r["tries"] == 2 and r["limit"] == "field authority"


def test_a_stuck_tip_is_a_wall_stall():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R], max_tries=2)
    mem, _ = run(nav, FakeTip(br, stuck=True))
    r = nav.report(mem)[0]
    assert not r["reached"] and r["tries"] == 2
    assert r["limit"] == "wall" and all(f[0] == "stall" for f in r["failures"])


def test_a_wrong_branch_is_detected_and_the_retry_takes_the_right_one():
    br = y_anatomy(child_angle_deg=20.0)
    a = math.radians(20.0)
    target = ("right", np.array([0, 0, -0.04]) + 0.025 * np.array([math.sin(a), 0, -math.cos(a)]), 1)
    nav = make_nav(br, [target])
    tip = FakeTip(br, omega=0.01, tilt_deg=3.0)  # leans to the left child at first
    mem, _ = run(nav, tip)
    r = nav.report(mem)[0]
    assert r["failures"] and r["failures"][0][0] == "wrong branch"
    assert r["reached"] and 2 <= r["tries"] <= 3


def test_carina_far_side_is_across_the_child_away_from_its_sibling():
    br = y_anatomy()
    plan = plan_to_target(br, *TARGET_R)
    away = np.asarray(plan.carina_away[0])
    # closed form for the symmetric 45 deg Y: right child (s, 0, -c), sibling (-s, 0, -c) -> (s, 0, c)
    assert away == pytest.approx([math.sin(math.radians(45)), 0.0, math.cos(math.radians(45))], abs=1e-9)
    trunk_only = plan_to_target(br, "mid", [0, 0, -0.02], 0)
    assert trunk_only.carinas == () and trunk_only.carina_away == ()
    # a child without a sibling: no side to keep away from
    lone = [br[0], br[1]]
    assert np.allclose(plan_to_target(lone, *TARGET_R).carina_away[0], 0.0)


def test_a_tip_jammed_on_the_apex_backs_off_and_the_far_side_try_passes():
    br = y_anatomy()
    assert DEFAULT_STRATEGIES[-1].carina_bias > 0 and all(s.carina_bias == 0 for s in DEFAULT_STRATEGIES[:-1])
    strategies = (Strategy("follow"), Strategy("slow", speed_factor=0.5),
                  Strategy("far_side", speed_factor=0.5, early_steer=6.0, carina_bias=0.5))
    nav = make_nav(br, [TARGET_R], strategies=strategies, max_tries=3)
    tip = FakeTip(br, omega=1.0, apex_lean_deg=4.0)  # passes only leaning >= 4 deg to the far side
    mem, t, qs = nav.initial_memory(), 0.0, []
    while t < 120.0 and mem["phase"] != "done":
        v, d = nav.step(mem, t, tip.p, tip.h, tip.q, b_tip=nav.field_magnitude * tip.h)
        tip.advance(v, d, 0.01)
        qs.append((tip.b, tip.arc, mem["phase"]))
        t += 0.01
    r = nav.report(mem)[0]
    assert r["reached"] and r["tries"] == 3
    assert [f[0] for f in r["failures"]] == ["stall", "stall"]
    assert [f[2] for f in r["failures"]] == ["follow", "slow"]
    # each retraction stops the tip about 3 radii up the trunk from the jammed carina (at 40 mm),
    # not back at home
    retracted = [arc for b, arc, ph in qs if ph == "retract_retry" and b == 0]
    assert min(retracted) == pytest.approx(0.04 - 3 * R_TRUNK, abs=1.5e-3)
    # without the far-side try, the navigator gives up and names the wall
    nav2 = make_nav(br, [TARGET_R], strategies=strategies[:2], max_tries=2)
    mem2, _ = run(nav2, FakeTip(br, omega=1.0, apex_lean_deg=4.0), t_end=120.0)
    r2 = nav2.report(mem2)[0]
    assert not r2["reached"] and r2["limit"] == "wall"


def test_timeout_counts_time_without_progress_not_the_try_length():
    br = y_anatomy()
    # the path (60 mm from the tip at 10 mm/s) takes about 6 s, more than twice the 2 s timeout:
    # it progresses, so no timeout
    nav = make_nav(br, [TARGET_R], timeout=2.0)
    mem, _ = run(nav, FakeTip(br, omega=3.0))
    r = nav.report(mem)[0]
    assert r["reached"] and r["tries"] == 1 and r["time_s"] > 2 * 2.0
    # a tip that never moves times out 0.5 s into each try (before 3 radii of insertion, a stall)
    nav = make_nav(br, [TARGET_R], timeout=0.5, stall_length=10.0, max_tries=2)
    mem, _ = run(nav, FakeTip(br, stuck=True))
    r = nav.report(mem)[0]
    assert not r["reached"] and [f[0] for f in r["failures"]] == ["timeout", "timeout"]
    fails = [t for t, text in mem["events"] if "failed" in text]
    assert fails and fails[0] == pytest.approx(0.5, abs=0.05)


def test_stall_length_is_at_most_three_local_radii():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R], stall_length=1.0, max_tries=1)  # 1 m: the lumen's 3 r = 12 mm decides
    mem, _ = run(nav, FakeTip(br, stuck=True))
    r = nav.report(mem)[0]
    assert r["failures"][0][0] == "stall"
    # at 10 mm/s from q = 0: 12 mm of insertion take 1.2 s
    assert [t for t, text in mem["events"] if "failed" in text][0] == pytest.approx(1.2, abs=0.05)


def test_the_insertion_limit_is_named_when_the_drive_stops_just_short_of_it():
    br = y_anatomy()
    nav = make_nav(br, [TARGET_R], max_insertion=0.030, max_tries=1)
    mem, _ = run(nav, FakeTip(br, q_max=0.0295))  # the target needs ~55 mm of insertion
    r = nav.report(mem)[0]
    assert not r["reached"] and r["failures"][0][0] == "insertion limit" and r["limit"] == "insertion limit"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="max_tries"):
        make_nav(y_anatomy(), [TARGET_R], max_tries=0)
    with pytest.raises(ValueError, match="at least one target"):
        Navigator([], y_anatomy(), axis=[0, 0, 1], speed=0.01, retract_speed=0.01, radius=0.003, home=0,
                  max_insertion=1, field_magnitude=0.003)


# ----------------------------------------------------------------------------------------------
# the Drake input device, one short simulated run
# ----------------------------------------------------------------------------------------------
def test_navigator_drives_the_bronchoscope_and_reports_per_target(tmp_path):
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    s = load_scenario("case1_bronchoscopy_basic_reference_stiffness")
    assert s.rod_control.input == "navigator"
    s.simulation.duration = 1.0
    m = run_scenario(s, tmp_path / "run")
    assert m["status"] == "ok", m.get("message")
    r = m["robots"]["bronchoscope"]
    nav = r["navigator"]
    assert [x["target"] for x in nav] == ["target_1", "target_2", "target_3", "target_4"]
    assert all(x["reached"] is False and x["limit"] == "time (run ended)" for x in nav)  # 1 s is short
    import pandas as pd

    cmd = pd.read_csv(tmp_path / "run" / "commands.csv")
    assert cmd["insertion_m_per_s"].abs().max() <= s.rod_control.max_insertion_speed + 1e-12
    d = cmd[["field_x", "field_y", "field_z"]].to_numpy()
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert r["max_insertion_m"] <= s.rod_control.max_insertion + 1e-6
