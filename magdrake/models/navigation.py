"""A navigator for continuum robots: a competent teleoperator as pure Python (no Drake).

Given the anatomy's centerline graph (branches with a parent, the parent point they start
at, points and radii), the navigator plans the branch chain from the entry to each target
(:func:`plan_to_target`) and drives the command ``[insertion speed, field direction]`` from
the watched tip (position, heading, insertion coordinate; optionally the field measured at the
tip magnet), one target after the other (:class:`Navigator`).

Per control tick of a try:

* the tip's place on the plan is the closest path point (arc length s, lateral offset);
* it aims at the path point ``lookahead`` local radii ahead; within ``early_steer`` radii
  before a carina (where the plan leaves a branch for a child) it aims at the child branch,
  two radii past the carina, so the field turns the tip into the right child *before* the
  junction; with a strategy's ``carina_bias`` > 0 that aim point is moved ``carina_bias`` local
  radii off the child's centerline, away from its sibling branches (an operator keeps the tip on
  the far side of the carina's apex: it neither jams on the apex nor slides into the sibling);
* the commanded field direction is the tip heading h rotated towards the aim u by
  a = min(max_angle, gain x angle(h, u)) (up to 90 deg: the deviation of maximum torque);
* a try ends **reached** when the tip is within ``radius`` of the target; it **fails** when the
  tip is nearer a branch off the plan than the plan by more than half a local radius
  (*wrong branch*), when the insertion grows by ``stall_length`` (at most three local radii: a
  narrow lumen buckles a pushed rod sooner) while s grows by less than a quarter of it (*stall*),
  when s passes the target by more than ``radius`` (*overshoot*), at the insertion limit (within
  1 mm: the drive stops just short of it) or when the tip has not progressed by half a local radius along the
  plan for ``timeout`` (*timeout*: a slow, pulsed try that progresses is not cut short).

After a failed try it retracts until the tip is ``retract_margin`` radii behind the last carina
before the failure point (a carina up to two radii ahead of it counts: a tip jammed on the apex
backs off that carina, not the one before) and tries again with the next :class:`Strategy`
(other lookahead, gain, speed, pulsed insertion, aim on the carina's far side), at most
``max_tries`` tries per target; then it gives the
target up and names the limit that stopped it:

* ``field authority``: the field measured at the tip stayed below 80 % of the commanded
  magnitude for more than 30 % of the try (the actuator could not supply it: current limits,
  arm reach or singularity);
* ``bending bound``: at the failure the commanded deviation was saturated (a = max_angle) while
  the heading was still more than 15 deg off the aim: the largest magnetic torque m B cannot
  bend the rod enough (its stiffness E I);
* ``wall``: the tip stalled or slid into the wrong branch with the field able to turn it
  (contact with the wall, friction);
* ``insertion limit``: the insertion coordinate reached its bound first.

The memory is a dict of plain values (deep-copied by the Drake wrapper into the Context);
:meth:`Navigator.step` returns a new command and appends to the memory only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LumenBranch", "NavigationPlan", "Strategy", "DEFAULT_STRATEGIES", "plan_to_target",
           "Navigator", "LIMITS"]

LIMITS = ("field authority", "bending bound", "wall", "insertion limit")


@dataclass(frozen=True)
class LumenBranch:
    """One centerline branch in world coordinates (m): starts at ``points`` of its ``parent``
    branch number ``parent_index`` (-1 parent: the root)."""

    id: int
    parent: int
    parent_index: int
    points: np.ndarray
    radii: np.ndarray


@dataclass(frozen=True)
class NavigationPlan:
    """Path from the entry to one target along the branch chain."""

    target: str
    target_position: np.ndarray
    path: np.ndarray          # (K, 3) m
    s: np.ndarray             # (K,) arc length, m
    r: np.ndarray             # (K,) lumen radius, m
    chain: tuple              # branch ids from the root to the target's branch
    carinas: tuple            # arc lengths (m) where the plan enters the next branch of the chain
    bending_deg: float        # angle between the path's first and last tangents
    carina_away: tuple = ()   # per carina: unit vector across the child, away from its siblings (or 0)


@dataclass(frozen=True)
class Strategy:
    """How one try steers and advances (lengths in local lumen radii)."""

    name: str
    lookahead: float = 2.0
    early_steer: float = 3.0
    gain: float = 3.0
    max_angle_deg: float = 90.0
    speed_factor: float = 1.0
    pulse_s: float = 0.0      # > 0: advance and pause alternately for this long (s)
    carina_bias: float = 0.0  # aim this many radii off the child's centerline, away from its siblings


DEFAULT_STRATEGIES = (
    Strategy("follow"),
    Strategy("early_steer_slow", lookahead=3.0, early_steer=6.0, gain=5.0, speed_factor=0.5),
    Strategy("pulsed", lookahead=1.5, early_steer=4.0, gain=6.0, speed_factor=0.5, pulse_s=0.4),
    Strategy("pulsed_far_side", lookahead=1.5, early_steer=6.0, gain=6.0, speed_factor=0.5, pulse_s=0.4,
             carina_bias=0.75),
)


def _angle(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-15 or nb < 1e-15:
        return 0.0
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b)))


def _away_from_siblings(by_id, child, r) -> np.ndarray:
    """Unit vector across ``child``'s first ``3 r`` of centerline, pointing away from the mean
    direction of the branches that leave its parent at the same junction (zero if none)."""
    def start_dir(b):
        pts = np.asarray(b.points, float)
        d = np.linalg.norm(pts - pts[0], axis=1)
        k = int(np.argmax(d >= 3.0 * r)) if (d >= 3.0 * r).any() else len(pts) - 1
        v = pts[k] - pts[0]
        n = np.linalg.norm(v)
        return v / n if n > 1e-12 else None

    tc = start_dir(child)
    if tc is None:
        return np.zeros(3)
    p0 = np.asarray(child.points[0], float)
    sib = [start_dir(b) for b in by_id.values() if b.parent == child.parent and b.id != child.id
           and len(b.points) and np.linalg.norm(np.asarray(b.points[0], float) - p0) <= 2.0 * r]
    sib = [v for v in sib if v is not None]
    if not sib:
        return np.zeros(3)
    ts = np.mean(sib, axis=0)
    w = -(ts - (ts @ tc) * tc)
    n = np.linalg.norm(w)
    return w / n if n > 1e-9 else np.zeros(3)


def plan_to_target(branches, name: str, position, branch_id: int) -> NavigationPlan:
    """Branch chain from the root to ``branch_id``, cut at the point nearest ``position``
    (the target appended); ValueError for an unknown branch."""
    by_id = {b.id: b for b in branches}
    if branch_id not in by_id:
        raise ValueError(f"target {name!r}: branch {branch_id} is not in the centerline graph "
                         f"(branches {sorted(by_id)})")
    chain, b = [], by_id[branch_id]
    seen = set()
    while True:
        if b.id in seen:
            raise ValueError(f"target {name!r}: the branch parents form a cycle at branch {b.id}")
        seen.add(b.id)
        chain.append(b)
        if b.parent < 0:
            break
        b = by_id[b.parent]
    chain.reverse()
    pts, rad, joins = [], [], []
    for i, b in enumerate(chain):
        stop = chain[i + 1].parent_index + 1 if i + 1 < len(chain) else len(b.points)
        seg, rr = np.asarray(b.points[:stop], float), np.asarray(b.radii[:stop], float)
        if pts and np.allclose(seg[0], pts[-1][-1]):
            seg, rr = seg[1:], rr[1:]
        pts.append(seg)
        rad.append(rr)
        if i + 1 < len(chain):
            joins.append(sum(len(p) for p in pts) - 1)
    P, Rr = np.vstack(pts), np.concatenate(rad)
    pos = np.asarray(position, float)
    k = int(np.argmin(np.linalg.norm(P - pos, axis=1)))
    if k > 0 and (P[k] - P[k - 1]) @ (pos - P[k]) < 0:
        k -= 1
    P, Rr = np.vstack([P[:k + 1], pos]), np.concatenate([Rr[:k + 1], Rr[k:k + 1]])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(P, axis=0), axis=1) > 1e-12])
    P, Rr = P[keep], Rr[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    carinas = tuple(float(s[j]) for j in joins if j <= k)
    away = tuple(_away_from_siblings(by_id, chain[i + 1], float(Rr[min(j, len(Rr) - 1)]))
                 for i, j in enumerate(joins) if j <= k)
    t0 = P[min(1, len(P) - 1)] - P[0]
    t1 = P[-1] - P[max(len(P) - 2, 0)]
    return NavigationPlan(name, pos, P, s, Rr, tuple(b.id for b in chain), carinas, _angle(t0, t1), away)


@dataclass
class Navigator:
    """The navigator's logic (see the module docstring); all lengths m, times s, speeds m/s."""

    plans: list
    branches: list
    axis: np.ndarray
    speed: float
    retract_speed: float
    radius: float
    home: float
    max_insertion: float
    field_magnitude: float
    strategies: tuple = DEFAULT_STRATEGIES
    max_tries: int = 4
    stall_length: float = 0.01
    retract_margin: float = 3.0
    timeout: float = 30.0
    dwell: float = 0.3
    _pts: np.ndarray = field(init=False, repr=False)
    _ids: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not self.plans:
            raise ValueError("the navigator needs at least one target")
        if self.max_tries < 1:
            raise ValueError(f"max_tries must be >= 1, got {self.max_tries}")
        self.axis = np.asarray(self.axis, float) / np.linalg.norm(self.axis)
        self._pts = np.vstack([np.asarray(b.points, float) for b in self.branches])
        self._ids = np.concatenate([np.full(len(b.points), b.id) for b in self.branches])

    # -- memory ---------------------------------------------------------------------------
    def initial_memory(self) -> dict:
        return {"k": 0, "phase": "advance", "since": 0.0, "events": (), "results": (),
                **self._fresh_target(0.0)}

    def _fresh_target(self, t) -> dict:
        return {"try": 0, "t_start": t, "closest": math.inf, "fails": (), **self._fresh_try(t, None)}

    def _fresh_try(self, t, q) -> dict:
        return {"try_t0": t, "stall_q": q, "stall_s": None, "short_t": 0.0, "last_t": t, "best_s": None, "prog_t": t,
                "max_dev": 0.0, "max_bend": 0.0, "max_field": 0.0, "sat": False, "off": 0.0,
                "retract_to": None}

    # -- geometry -------------------------------------------------------------------------
    def locate(self, plan: NavigationPlan, p):
        """(arc length, lateral offset, local radius) of the path point closest to p."""
        d = np.linalg.norm(plan.path - p, axis=1)
        j = int(np.argmin(d))
        return float(plan.s[j]), float(d[j]), float(max(plan.r[j], 1e-9))

    def wrong_branch(self, plan: NavigationPlan, p, lateral, r) -> bool:
        """True if the tip is closer to a branch off the plan than to the plan by > r / 2."""
        d = np.linalg.norm(self._pts - p, axis=1)
        off = ~np.isin(self._ids, plan.chain)
        if not off.any():
            return False
        return bool(d[off].min() + 0.5 * r < lateral)

    def aim(self, plan: NavigationPlan, p, s, r, strat: Strategy):
        ahead, shift = s + strat.lookahead * r, None
        for i, c in enumerate(plan.carinas):
            if s <= c <= s + strat.early_steer * r:
                ahead = max(ahead, c + 2.0 * r)
                if strat.carina_bias > 0 and i < len(plan.carina_away):
                    shift = strat.carina_bias * r * np.asarray(plan.carina_away[i], float)
                break
        j = min(int(np.searchsorted(plan.s, ahead)), len(plan.path) - 1)
        u = plan.path[j] - p if shift is None else plan.path[j] + shift - p
        n = np.linalg.norm(u)
        return u / n if n > 1e-12 else plan.path[-1] - plan.path[-2]

    # -- one tick -------------------------------------------------------------------------
    def step(self, mem: dict, t: float, p, h, q: float, b_tip=None):
        """New command (insertion speed m/s, unit field direction) for the tip at ``p`` with
        heading ``h``, insertion ``q`` and (optional) field ``b_tip`` (T) at the tip magnet.
        Updates ``mem`` in place (events and results are appended)."""
        p, h = np.asarray(p, float), np.asarray(h, float) / np.linalg.norm(h)
        straight = (0.0, self.axis.copy())
        ph = mem["phase"]
        if ph == "done":
            return straight
        plan = self.plans[mem["k"]]
        strat = self.strategies[min(mem["try"], len(self.strategies) - 1)]
        dt = max(t - mem["last_t"], 0.0)
        mem["last_t"] = t
        dist = float(np.linalg.norm(plan.target_position - p))
        mem["closest"] = min(mem["closest"], dist)
        mem["max_bend"] = max(mem["max_bend"], _angle(self.axis, h))
        if ph == "advance":
            s, lat, r = self.locate(plan, p)
            if mem["stall_s"] is None:
                mem["stall_q"], mem["stall_s"] = q, s
            if mem["best_s"] is None or s > mem["best_s"] + 0.5 * r:
                mem["best_s"], mem["prog_t"] = s, t
            if b_tip is not None:
                bn = float(np.linalg.norm(b_tip))
                mem["max_field"] = max(mem["max_field"], bn)
                if bn < 0.8 * self.field_magnitude:
                    mem["short_t"] += dt
            if dist <= self.radius:
                return self._finish(mem, t, plan, True, None, "reached")
            reason = None
            if self.wrong_branch(plan, p, lat, r):
                reason = "wrong branch"
            elif q - mem["stall_q"] >= min(self.stall_length, 3.0 * r):
                if s - mem["stall_s"] < 0.25 * (q - mem["stall_q"]):
                    reason = "stall"
                mem["stall_q"], mem["stall_s"] = q, s
            if reason is None and s > plan.s[-1] + self.radius:
                reason = "overshoot"
            if reason is None and q >= self.max_insertion - 1e-3:
                reason = "insertion limit"
            if reason is None and t - mem["prog_t"] > self.timeout:
                reason = "timeout"
            u = self.aim(plan, p, s, r, strat)
            if reason is not None:
                return self._fail(mem, t, plan, s, r, q, reason, h, u, strat)
            theta = math.radians(_angle(h, u))
            a = min(math.radians(strat.max_angle_deg), strat.gain * theta)
            mem["sat"] = bool(a >= math.radians(strat.max_angle_deg) - 1e-9)
            mem["off"] = math.degrees(theta)
            mem["max_dev"] = max(mem["max_dev"], math.degrees(a))
            w = u - (u @ h) * h
            nw = np.linalg.norm(w)
            d = h if nw < 1e-9 else math.cos(a) * h + math.sin(a) * w / nw
            v = self.speed * strat.speed_factor
            if strat.pulse_s > 0 and int((t - mem["try_t0"]) / strat.pulse_s) % 2 == 1:
                v = 0.0
            return (v, d)
        if ph == "dwell_target":
            if t - mem["since"] >= self.dwell:
                mem.update(phase="retract_home", since=t)
            return (0.0, h)
        if ph == "retract_retry":
            if q <= mem["retract_to"] + 1e-4:
                mem.update(phase="advance", since=t, **self._fresh_try(t, None))
            return (-self.retract_speed, h)
        if ph == "retract_home":
            if q <= self.home + 1e-4:
                mem.update(phase="dwell_home", since=t)
            else:
                return (-self.retract_speed, self.axis.copy())
        if ph == "dwell_home":
            if t - mem["since"] >= self.dwell:
                if mem["k"] + 1 >= len(self.plans):
                    mem.update(phase="done", since=t)
                else:
                    mem.update(k=mem["k"] + 1, phase="advance", since=t, **self._fresh_target(t))
        return straight

    def _event(self, mem, t, text):
        mem["events"] = mem["events"] + ((t, text),)

    def _limit(self, mem, t, reason, h, u, strat) -> str:
        if reason == "insertion limit":
            return "insertion limit"
        span = max(t - mem["try_t0"], 1e-9)
        if mem["short_t"] > 0.3 * span:
            return "field authority"
        if mem["sat"] and _angle(h, u) > 15.0:
            return "bending bound"
        return "wall"

    def _fail(self, mem, t, plan, s, r, q, reason, h, u, strat):
        limit = self._limit(mem, t, reason, h, u, strat)
        mem["fails"] = mem["fails"] + ((reason, limit, strat.name),)
        mem["try"] += 1
        self._event(mem, t, f"{plan.target}: try {mem['try']} ({strat.name}) failed: {reason} "
                            f"({limit}), closest approach {1e3 * mem['closest']:.1f} mm")
        if mem["try"] >= self.max_tries:
            return self._finish(mem, t, plan, False, limit, reason)
        behind = [c for c in plan.carinas if c < s + 2.0 * r]
        back = (s - behind[-1]) if behind else 0.0
        mem.update(phase="retract_retry", since=t,
                   retract_to=max(self.home, q - back - self.retract_margin * r))
        return (-self.retract_speed, h)

    def _finish(self, mem, t, plan, reached, limit, reason):
        if not reached:
            tries = [f[1] for f in mem["fails"]]
            limit = max(set(tries), key=lambda x: (tries.count(x), -tries[::-1].index(x)))
        res = {"target": plan.target, "reached": bool(reached), "tries": int(mem["try"] + (1 if reached else 0)),
               "time_s": float(t - mem["t_start"]), "closest_approach_m": float(mem["closest"]),
               "max_field_T": float(mem["max_field"]) if mem["max_field"] > 0 else float(self.field_magnitude),
               "max_field_deviation_deg": float(mem["max_dev"]), "max_bending_deg": float(mem["max_bend"]),
               "path_bending_deg": float(plan.bending_deg), "limit": None if reached else limit,
               "failures": [list(f) for f in mem["fails"]]}
        mem["results"] = mem["results"] + (res,)
        self._event(mem, t, f"reached {plan.target} in {res['tries']} tries" if reached else
                    f"gave {plan.target} up after {res['tries']} tries: {limit}")
        mem.update(phase="dwell_target" if reached else "retract_home", since=t)
        return (0.0, self.axis.copy()) if not reached else (0.0, np.asarray(plan.path[-1] - plan.path[-2]) /
                                                             max(np.linalg.norm(plan.path[-1] - plan.path[-2]), 1e-12))

    def report(self, mem) -> list:
        """Per target (in order) the result dicts; targets not finished are listed as such."""
        out = [dict(r) for r in mem["results"]]
        done = {r["target"] for r in out}
        for plan in self.plans:
            if plan.target not in done:
                out.append({"target": plan.target, "reached": False, "tries": int(mem.get("try", 0))
                            if plan is self.plans[mem["k"]] else 0, "time_s": None,
                            "closest_approach_m": float(mem["closest"]) if plan is self.plans[mem["k"]] else None,
                            "limit": "time (run ended)", "failures": []})
        return out
