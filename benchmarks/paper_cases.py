"""Every MagRobot paper case run side by side with the paper's figures (issue 17).

    python benchmarks/paper_cases.py [--cases PATTERN ...] [--runs DIR] [--reuse] [--write-doc]

Runs validation I and II, use case I x3, use case II x3 and use case III x3, each in its true
(``<name>``) and, where it exists, its paper-equivalent variant (``<name>_reference_stiffness``:
the reference simulator's effective parameters), prints our figures beside the paper's in the
paper's units and measures, and with ``--write-doc`` rewrites ``docs/paper_comparison.md``
(the table and the sentence that explains each difference). Teleoperated cases (validation I,
use case I) are driven by the navigator (``rod_control.input: navigator``) in both variants.

Each run's results folder goes to ``--runs`` (default ``runs/paper_cases``); ``--reuse`` takes a
case's figures from its folder when the folder holds a finished run (``metrics.json``) instead
of running it again; a case neither run nor found is listed as "not run" with the reason. The
full set takes about an hour of CPU on one core; ``--cases`` picks cases by a substring of
their key (e.g. ``--cases case1 validation2``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

NAV = ["rod_control.input=navigator"]


@dataclass
class Case:
    key: str                 # unique: <case>/<variant>
    paper_case: str          # row label
    scenario: str
    variant: str             # "true" or "reference"
    kind: str                # rod_targets | path | capsule | validation2
    paper: str               # the paper's figure, in its units
    goal: str = ""           # issue 17's goal for this row
    overrides: list = field(default_factory=list)


CASES = [
    Case("validation1/true", "Validation I (phantom)", "validation1_phantom", "true", "rod_targets",
         "teleoperated along one recorded trajectory; sim vs experiment RMS 3.18 mm, 3.02 deg",
         "every outlet, 29 G, zero force",
         NAV + ["simulation.duration=240", "rod_control.max_insertion=0.12"]),  # as the reference variant
    Case("validation1/reference", "Validation I (phantom)", "validation1_phantom_reference_stiffness", "reference",
         "rod_targets", "teleoperated along one recorded trajectory; sim vs experiment RMS 3.18 mm, 3.02 deg",
         "every outlet, 29 G, zero force"),
    Case("validation2/true", "Validation II (capsule, H-M coils)", "validation2_capsule_hm_coils", "true",
         "validation2", "sim vs experiment RMS 3.20 mm, 5.04 deg"),
    Case("case1_basic/true", "Use case I, basic (12 G, 0.03 A m^2)", "case1_bronchoscopy_basic", "true",
         "rod_targets", "target 1 reached; max bending 55 deg", "", NAV + ["simulation.duration=120"]),
    Case("case1_basic/reference", "Use case I, basic (12 G, 0.03 A m^2)",
         "case1_bronchoscopy_basic_reference_stiffness", "reference", "rod_targets",
         "target 1 reached; max bending 55 deg", "target 1"),
    Case("case1_design1/true", "Use case I, design 1 (24 G, 0.03 A m^2)", "case1_bronchoscopy_design1", "true",
         "rod_targets", "targets 1-3 reached; max bending 85 deg", "", NAV + ["simulation.duration=120"]),
    Case("case1_design1/reference", "Use case I, design 1 (24 G, 0.03 A m^2)",
         "case1_bronchoscopy_design1_reference_stiffness", "reference", "rod_targets",
         "targets 1-3 reached; max bending 85 deg", "targets 1-3"),
    Case("case1_design2/true", "Use case I, design 2 (24 G, 0.05 A m^2)", "case1_bronchoscopy_design2", "true",
         "rod_targets", "all four targets reached", "", NAV + ["simulation.duration=120"]),
    Case("case1_design2/reference", "Use case I, design 2 (24 G, 0.05 A m^2)",
         "case1_bronchoscopy_design2_reference_stiffness", "reference", "rod_targets",
         "all four targets reached", "all four targets"),
    Case("case2_three/true", "Use case II, three coils", "case2_aortic_three_coils", "true", "path",
         "orientation error 12.46 deg mean, position error up to 9.62 mm, frequent collisions"),
    Case("case2_six/true", "Use case II, six coils", "case2_aortic_six_coils", "true", "path",
         "(the paper's text: six coils) 2.21 mm, 11.25 deg, no collision"),
    Case("case2_eight/true", "Use case II, eight coils", "case2_aortic_eight_coils", "true", "path",
         "2.21 mm, 11.25 deg RMS, no collision"),
    Case("case2_eight/reference", "Use case II, eight coils", "case2_aortic_eight_coils_reference_stiffness",
         "reference", "path", "2.21 mm, 11.25 deg RMS, no collision", "<= 2.21 mm RMS, no wall contact"),
    Case("case3_single/true", "Use case III, one arm", "case3_single_arm", "true", "capsule",
         "diverges: the arm reaches a singular pose"),
    Case("case3_dual/true", "Use case III, two arms", "case3_dual_arm", "true", "capsule", "1.42 mm RMS"),
    Case("case3_two_capsules/true", "Use case III, two arms, two capsules", "case3_dual_arm_two_capsules", "true",
         "capsule", "0.35 mm and 0.48 mm RMS"),
]


# ----------------------------------------------------------------------------------------------
# figures from a results folder
# ----------------------------------------------------------------------------------------------
def _rod(m):
    rob = m.get("robots", {})
    for v in rob.values():
        if "max_bending_deg" in v and ("targets" in v or "lateral_error_rms_m" in v):
            return v
    return next(iter(rob.values()), {})


def _contact(r):
    f = r.get("max_contact_force_N")
    n = r.get("collision_count")
    if f is None:
        return "contact n/a"
    return f"max wall force {f:.3g} N ({n} contacts)" if n else "no wall contact"


def rod_targets_figures(m) -> str:
    r = _rod(m)
    nav = r.get("navigator")
    parts = []
    if nav:
        for x in nav:
            name = x["target"].replace("target_", "T").replace("outlet_", "")
            if x["reached"]:
                parts.append(f"{name} reached ({x['tries']} tr., {x['time_s']:.0f} s, "
                             f"{x.get('max_bending_deg', float('nan')):.0f} deg)")
            else:
                ca = x.get("closest_approach_m")
                parts.append(f"{name} not reached ({x['tries']} tr.; closest {1e3 * ca:.0f} mm; limit: {x['limit']})"
                             if ca is not None and math.isfinite(ca) else f"{name} not reached ({x['limit']})")
    else:
        for name, x in r.get("targets", {}).items():
            parts.append(f"{name} {'reached' if x['reached'] else 'not reached'} ({1e3 * x['min_distance_m']:.0f} mm)")
    n = sum(1 for x in (nav or []) if x["reached"]) if nav else r.get("n_targets_reached", 0)
    extra = [f"{n} reached", f"max bending {r.get('max_bending_deg', float('nan')):.1f} deg"]
    if r.get("max_tip_field_T") is not None:
        extra.append(f"tip field <= {1e4 * r['max_tip_field_T']:.1f} G")
    if r.get("max_tip_force_N") is not None:
        extra.append(f"tip force <= {1e3 * r['max_tip_force_N']:.2g} mN")
    extra.append(_contact(r))
    return "; ".join(parts) + ". " + ", ".join(extra)


def lateral_history(scenario_name: str, overrides, run_dir: Path, robot: str):
    """(time s, lateral distance m of the tip from the followed centerline) per logged sample while
    the tip is past the path's start, as in the run's metrics (builders/rod_metrics.py): the
    path is the scenario's own (rod_control.path_target on its anatomy), sampled every 0.2 mm."""
    import pandas as pd

    from magdrake.builders.rod_anatomy import centerline_to_target, geometry_anatomy
    from magdrake.models.trajectory import PathTrajectory
    from magdrake.scenario_io import load_scenario

    s = load_scenario(scenario_name, list(overrides))
    rc = s.rod_control
    anatomy, X_WA = geometry_anatomy(s)
    path = PathTrajectory(centerline_to_target(anatomy, rc.path_target, X_WA), None, rc.insertion_speed, 0.0,
                          rc.path_degree, "path_tangent")
    grid = path.position_at_arclength(np.linspace(0, path.total_length, max(int(path.total_length / 2e-4), 2)))
    d = pd.read_csv(run_dir / "timeseries.csv")
    tip = d[[f"{robot}.tip_{c}_m" for c in "xyz"]].to_numpy()
    lat = np.array([np.min(np.linalg.norm(grid - p, axis=1)) for p in tip])
    ins = d[f"{robot}.insertion_m"].to_numpy()
    moving = ins > ins[0] + 1e-9
    return d["time_s"].to_numpy()[moving], lat[moving]


def path_figures(m, case: Case | None = None, run_dir: Path | None = None) -> str:
    r = _rod(m)
    lat = r.get("lateral_error_rms_m")
    if lat is None:
        return "no path metrics"
    text = (f"lateral {1e3 * lat:.2f} mm RMS ({1e3 * r['lateral_error_max_m']:.1f} max), heading "
            f"{r.get('heading_error_rms_deg', float('nan')):.2f} deg RMS, path completed "
            f"{'yes' if r.get('path_completed') else 'no'}, {_contact(r)}")
    t_hit = r.get("first_contact_time_s")
    if t_hit is not None and case is not None and run_dir is not None and (run_dir / "timeseries.csv").is_file():
        robot = next(n for n, v in m["robots"].items() if v is r)
        t, la = lateral_history(case.scenario, case.overrides, run_dir, robot)
        before = la[t < t_hit]
        if len(before):
            rms = np.sqrt(np.mean(before**2))
            text += (f"; before the first wall contact (at {t_hit:.2f} s): lateral {1e3 * rms:.2f}"
                     f" mm RMS ({1e3 * before.max():.1f} max)")
    return text


def capsule_figures(m) -> str:
    out = []
    for name, r in m.get("robots", {}).items():
        if "position_rms_m" in r:
            out.append(f"{name} {1e3 * r['position_rms_m']:.2f} mm RMS ({1e3 * r['position_max_m']:.1f} max)")
    ev = [e for e in m.get("events", []) if e.get("kind") in ("singularity", "diverged")]
    if ev:
        out.append(f"{ev[0]['kind']} at {ev[0]['time']:.1f} s")
    return ", ".join(out) or "no capsule metrics"


def _axis_angle_deg(a, b):
    """Angle between two lines (sign-free), rows of a and b, degrees."""
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(a * b, axis=1)), 0.0, 1.0)))


def validation2_measure(run_dir: Path) -> dict:
    """The paper's measure (Fig. 7 e-f): trajectory against trajectory. For every logged sample of
    the simulated capsule: the Euclidean distance to the nearest point of the other trajectory
    and the angle between the capsule's long axis (its yaw, in the surface plane) and the long
    axis the other trajectory has there (across its heading: the capsule rolls). The
    experiment's trajectory is not public, so the planned square-wave trajectory (the desired
    point's path over the whole run, densified) stands in for it."""
    import pandas as pd

    d = pd.read_csv(run_dir / "timeseries.csv")
    p = d[["capsule.x_m", "capsule.y_m"]].to_numpy()
    ax = d[["capsule.axis_x", "capsule.axis_y", "capsule.axis_z"]].to_numpy()
    q = d[["capsule.desired_x_m", "capsule.desired_y_m"]].to_numpy()
    hq = d[["capsule.desired_heading_x", "capsule.desired_heading_y", "capsule.desired_heading_z"]].to_numpy()
    # densify the reference trajectory (linear between samples) to 0.1 mm
    dense, dh = [q[:1]], [hq[:1]]
    for k in range(1, len(q)):
        n = max(1, int(np.ceil(np.linalg.norm(q[k] - q[k - 1]) / 1e-4)))
        t = np.linspace(0, 1, n + 1)[1:, None]
        dense.append(q[k - 1] + t * (q[k] - q[k - 1]))
        dh.append(np.repeat(hq[k][None], n, axis=0))
    Q, HQ = np.vstack(dense), np.vstack(dh)
    dist = np.empty(len(p))
    near = np.empty(len(p), dtype=int)
    for s in range(0, len(p), 500):
        dd = np.linalg.norm(p[s:s + 500, None, :] - Q[None], axis=2)
        near[s:s + 500] = np.argmin(dd, axis=1)
        dist[s:s + 500] = dd[np.arange(len(dd)), near[s:s + 500]]
    # a rolling capsule's long axis lies across its path: the reference axis is z x (path heading)
    across = np.cross(np.array([0.0, 0.0, 1.0]), HQ[near])
    ax_plane = ax.copy()
    ax_plane[:, 2] = 0.0  # its yaw: the long axis projected on the surface plane
    ang = _axis_angle_deg(ax_plane + 1e-15, across)
    timed = np.linalg.norm(p - q, axis=1)
    # the planned path turns its heading at once at each corner; the capsule's yaw follows with a
    # lag that an experiment shares: the orientation error from SETTLE s after the latest corner on
    t = d["time_s"].to_numpy()
    corner = np.r_[True, np.any(np.abs(np.diff(hq, axis=0)) > 1e-6, axis=1)]
    last = np.maximum.accumulate(np.where(corner, t, -np.inf))
    settled = t - last >= SETTLE_S
    return {"position_rms_m": float(np.sqrt(np.mean(dist**2))), "position_max_m": float(dist.max()),
            "orientation_rms_deg": float(np.sqrt(np.mean(ang**2))), "orientation_max_deg": float(ang.max()),
            "orientation_settled_rms_deg": float(np.sqrt(np.mean(ang[settled]**2))) if settled.any() else None,
            "time_matched_position_rms_m": float(np.sqrt(np.mean(timed**2)))}


#: Validation II: seconds after a corner of the planned path from which the capsule's yaw counts as settled.
SETTLE_S = 3.0


def validation2_figures(m, run_dir: Path) -> str:
    v = validation2_measure(run_dir)
    return (f"trajectory vs trajectory (planned square wave standing in for the experiment): "
            f"{1e3 * v['position_rms_m']:.2f} mm RMS ({1e3 * v['position_max_m']:.1f} max), "
            f"{v['orientation_rms_deg']:.2f} deg RMS ({v['orientation_max_deg']:.0f} max)"
            + (f", {v['orientation_settled_rms_deg']:.2f} deg RMS from {SETTLE_S:g} s after each corner on"
               if v["orientation_settled_rms_deg"] is not None else "")
            + f"; against the moving desired point instead: {1e3 * v['time_matched_position_rms_m']:.2f} mm RMS")


def figures(case: Case, m: dict, run_dir: Path) -> str:
    nav = _rod(m).get("navigator") or []
    finished = bool(nav) and all(x.get("limit") != "time (run ended)" for x in nav)
    if m.get("status") == "interrupted" and finished:  # stopped (SIGINT) once the navigator was done
        head = f"(stopped at {m.get('sim_time_s', float('nan')):.0f} s, the navigator done) "
    elif m.get("status") != "ok":
        head = f"status {m.get('status')}: {m.get('message', '')[:120]}. "
    else:
        head = ""
    if case.kind == "rod_targets":
        return head + rod_targets_figures(m)
    if case.kind == "path":
        return head + path_figures(m, case, run_dir)
    if case.kind == "validation2":
        return head + validation2_figures(m, run_dir)
    return head + capsule_figures(m)


# ----------------------------------------------------------------------------------------------
# running
# ----------------------------------------------------------------------------------------------
def run_case(case: Case, runs: Path, reuse: bool) -> tuple[dict | None, str, float]:
    """(metrics or None, note, process CPU s of the run)."""
    out = runs / case.key.replace("/", "__")
    if reuse and (out / "metrics.json").is_file():
        return json.loads((out / "metrics.json").read_text()), f"reused {out.name}", _recorded_cpu(out)
    from magdrake.runner import run_scenario
    from magdrake.scenario_io import load_scenario

    s = load_scenario(case.scenario, list(case.overrides))
    if out.exists():
        import shutil

        if (out / "metrics.json").is_file() or not any(out.iterdir()):
            shutil.rmtree(out)
    c0 = time.process_time()
    m = run_scenario(s, out)
    cpu = time.process_time() - c0
    (out / CPU_FILE).write_text(json.dumps({"cpu_s": cpu, "sim_time_s": m.get("sim_time_s")}) + "\n")
    return m, "run here", cpu


#: Process CPU time of a run, kept in its folder so that a reused run still shows it.
CPU_FILE = "paper_cases_cpu.json"


def _recorded_cpu(out: Path) -> float:
    try:
        return float(json.loads((out / CPU_FILE).read_text())["cpu_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return float("nan")


#: Figures documented earlier, shown (labelled as such) for a case not run in this session.
DOCUMENTED = {
    "validation1/true": "scripted operator (not the navigator): only outlet_upper reached (0.8 mm); lower outlets "
                        "missed by 23 and 48 mm (issue 17, measured before the navigator)",
    "case1_basic/true": "scripted operator (not the navigator): 0 targets, max bending 38.9 deg (issue 17)",
    "case1_design1/true": "scripted operator (not the navigator): 0 targets, max bending 39.3 deg (issue 17)",
    "case1_design2/true": "scripted operator (not the navigator): 0 targets, max bending 39.8 deg (issue 17)",
    "case2_three/true": "lateral 34.2 mm RMS (59.3 max), heading 57.8 deg RMS, wall force max 669 mN "
                        "(docs/tracking_systems.md, 2026-12-13)",
    "case2_six/true": "lateral 1.44 mm RMS (3.07 max), heading 11.3 deg RMS, no wall contact "
                      "(docs/tracking_systems.md, 2026-12-13)",
    "case2_eight/true": "lateral 56.9 mm RMS (102.8 max), heading 103.5 deg RMS, wall force max 465 mN: the coils "
                        "that fit cannot give the 33 mT this tube needs (docs/tracking_systems.md, 2026-12-13)",
    "case3_single/true": "1.58 mm RMS (7.5 max), singularity event from 6.98 s (docs/capsules.md)",
    "case3_dual/true": "0.59 mm RMS (1.6 max), no singularity (docs/capsules.md)",
    "case3_two_capsules/true": "0.365 / 0.372 mm RMS (docs/capsules.md)",
}

EXPLAIN = {
    "validation1": "The paper compares one teleoperated trajectory with its experiment (no experiment data here); "
                   "our measure is whether the navigator reaches each outlet with the paper's 29 G and zero force. "
                   "With the true tube (E 120 MPa, E I 2.4e-5 N m^2) the largest magnetic torque, 0.025 A m^2 x "
                   "2.9 mT = 7.3e-5 N m, bends the free tip to a curvature of only 3 1/m: it cannot leave the "
                   "outer wall of the bend before the first bifurcation and every try for the lower outlets slides "
                   "into the upper branch (bending bound). With E/16 the curvature is 48 1/m and the navigator "
                   "reaches all three outlets (the lower ones on the pulsed and far-side tries); its peak wall "
                   "forces (up to 18 N, above 5 N for 2.4 s of the 87 s in the logged samples) come from the rod "
                   "pushed against a carina apex or at the insertion end before a stall is detected.",
    "validation2": "Trajectory against trajectory as in the paper's Fig. 7(e-f); the experiment's trajectory is not "
                   "public, so the planned square wave stands in for it: the figure is the simulated capsule's "
                   "distance from that path, not a sim-vs-experiment error. The planned path turns its heading "
                   "at once at each corner while the capsule yaws in place for a few seconds (a lag an experiment "
                   "shares), so the orientation RMS is also given from 3 s after each corner on.",
    "case1": "The true tube (E 100 MPa) is 16 times stiffer than the reference simulator's effective one: with the "
             "paper's fields the navigator reaches no target in any design, every try sliding into the wrong "
             "branch with the field at 90 deg to the tip (bending bound; max bending 39-40 deg, the walls' "
             "doing). With E/16, the paper's physics, the ranking is the paper's: basic target 1, design 1 "
             "targets 1-3, design 2 all four. Our max bending is the tip's angle from the entry axis over the "
             "whole run, the walls' guidance included (in the retries too), so it exceeds the paper's free "
             "bending figure for the basic case.",
    "case2": "The eight-coil layout's cored coils that fit give a few mT at the vessel, short of the 33 mT the true "
             "tube needs. The reference variant (its air-core dipole coils without current limits, E/16) follows "
             "the centerline closely until the tip passes the arch's apex (bending about 180 deg), where the "
             "soft tube snaps about 20 mm off the centerline and touches the wall: the figure before the first "
             "wall contact is given beside the whole run's. The true-stiffness rows are the layouts as specified "
             "(three coils: rank 3, so orientation only and no lateral position control, docs/tracking_systems.md; "
             "six coils: within the paper's figure; eight cored coils: short of field). Two single runs of the "
             "reference variant on 2026-12-22, not adopted: the scene file's friction 0.004 instead of the "
             "paper's Table 0.01 gave 8.70 mm RMS, first wall contact at 3.43 s (friction is not the cause); "
             "the heading PID gains divided by 16 (the loop gain of the true tube's tuning) gave 6.55 mm RMS, "
             "contact at 4.05 s (the gains matter, but they are not a reference-simulator parameter).",
    "case3": "Use case III has no stiffness difference; one variant only. One arm: the far side of the square lies "
             "at the edge of the UR5's reach, the elbow straightens and the singularity event fires, as the "
             "paper's divergence; two arms: our lateral controller (docs/capsules.md) keeps the error below the "
             "paper's figure.",
}


def write_doc(rows, path: Path, machine: str):
    lines = [
        "# The paper's cases side by side (issue 17)",
        "",
        "Written by `python benchmarks/paper_cases.py --write-doc` (do not edit the table by hand; the runs can",
        "be made a group at a time, `--cases case1_ validation1/`, and collected with `--no-run --write-doc`,",
        "which reads each results folder under `runs/paper_cases`). Each row: the",
        "paper's figure in its units and measure, our figure, and the variant (`true`: the specified tube and",
        "coils; `reference`: the reference simulator's effective parameters, `*_reference_stiffness`).",
        "Teleoperated cases are driven by the navigator (`rod_control.input: navigator`, models/navigation.py):",
        "per target reached or not, tries (`tr.`), time, closest approach and the limit that stopped it",
        "(`bending bound`: the commanded field was at 90 deg to the tip, the torque at its maximum, and the tip",
        "still more than 15 deg off its aim; `field authority`: the field at the tip below 80 % of the",
        "commanded one; `wall`: a stall or a slide into the wrong branch with the field able to turn the tip).",
        "Its four tries per target: `follow`, `early_steer_slow`, `pulsed`, `pulsed_far_side` (aiming on the",
        "carina's far side, away from the sibling branch), each after retracting behind the carina.",
        "Navigator runs are long (120 s or 240 s simulated) and the navigator is usually done well before: those",
        "marked \"stopped at N s, the navigator done\" were interrupted (SIGINT; the runner keeps the results) once",
        "the navigator had finished every target (its command held at zero speed for 3 s). The source column",
        "gives each run's simulated time, process CPU time (build and run, one core, the machine shared with",
        "other jobs) and RTFcpu (simulated over CPU time). A row \"not run in this session\" was not run for want",
        "of CPU time on the shared machine; where earlier figures exist they are shown, labelled with their source.",
        "",
        f"Machine: {machine}.",
        "",
        "| case | variant | paper | goal (issue 17) | ours | goal met | source |",
        "|---|---|---|---|---|---|---|",
    ]
    for case, text, note, met in rows:
        lines.append(f"| {case.paper_case} | {case.variant} | {case.paper} | {case.goal or '-'} | {text} | {met} | "
                     f"`{case.scenario}` ({note}) |")
    lines += ["", "## Goals of issue 17", ""]
    for case, text, note, met in rows:
        if case.goal:
            lines.append(f"- {case.paper_case}, {case.variant}: {case.goal}: **{met}**")
    lines += ["", "## Why the figures differ", ""]
    for k, v in EXPLAIN.items():
        lines.append(f"- **{k}**: {v}")
    lines += ["", VARIANTS_TEXT]
    path.write_text("\n".join(lines) + "\n")


VARIANTS_TEXT = """## Variants: each difference from the true-stiffness scenario and its source

| variant | field | true | reference | source |
|---|---|---|---|---|
| case1_bronchoscopy_{basic,design1,design2}_reference_stiffness | `robots[0].youngs_modulus` | 100 MPa | 6.25 MPa (E/16) | reference_implementation_notes.md, Pitfalls: its catheter bending stiffness is 1/16 of the specified tube's (a radius halved twice) |
| same | `rod_control.input` | replay of the scripted operator | navigator | issue 17, Required 1 (the paper's operator is a human with a haptic device) |
| same | `simulation.duration` | 24 s | 120 s | four targets with up to four tries each |
| validation1_phantom_reference_stiffness | `robots[0].youngs_modulus` | 120 MPa (paper Table I) | 7.5 MPa (E/16) | as above |
| same | `rod_control.input`, duration, `max_insertion` | replay, 40 s, 0.11 m | navigator, 240 s, 0.12 m | three outlets with up to four tries each; the farthest target is 107 mm of centerline in and the rod runs about 6 mm longer in the bends (0.11 m stopped the navigator 3.4 mm short); the true-stiffness navigator row uses the same three settings (`--cases validation1/true` overrides them), so the two rows differ in E only |
| case2_aortic_eight_coils_reference_stiffness | `robots[0].youngs_modulus` | 160 MPa (reference scene) | 10 MPa (E/16) | as above |
| same | coils | cored, 30 mm winding radius, 850 turns, 35 A, loop model | air core, 0.05 m radius, 100 turns, point dipole, 1e5 A limit | reference_implementation_notes.md: scene parameters (radius, turns, centres, axes) and Pitfalls (air-core point dipoles, unconstrained pseudo-inverse asking ~50 kA) |

Field magnitudes and magnet moments are the paper's in both variants (use case I: 12 / 24 G, 350 / 700
A m^2, tip 0.03 / 0.05 A m^2; validation I: 29 G, 17.5 A m^2), as the issues give them.
"""


def goal_met(case: Case, m: dict | None) -> str:
    if not case.goal:
        return "-"
    if m is None:
        return "not run"
    r = _rod(m)
    nav = r.get("navigator") or []
    reached = {x["target"] for x in nav if x["reached"]}
    if case.key.startswith("validation1"):
        return "yes" if len(reached) == 3 else f"no ({len(reached)} of 3)"
    if case.key.startswith("case1_basic"):
        return "yes" if "target_1" in reached else "no"
    if case.key.startswith("case1_design1"):
        return "yes" if {"target_1", "target_2", "target_3"} <= reached else f"no ({sorted(reached)})"
    if case.key.startswith("case1_design2"):
        return "yes" if len(reached) == 4 else f"no ({len(reached)} of 4)"
    if case.key.startswith("case2_eight"):
        lat = r.get("lateral_error_rms_m")
        ok = lat is not None and lat <= 2.21e-3 and not r.get("collision_count")
        if ok or lat is None:
            return "yes" if ok else "no"
        n = r.get("collision_count") or 0
        return f"no ({1e3 * lat:.2f} mm RMS" + (f", {n} wall contacts)" if n else ")")
    return "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="*", default=[], help="substrings of case keys to run (default: all)")
    ap.add_argument("--runs", default="runs/paper_cases", help="folder of the results folders")
    ap.add_argument("--reuse", action="store_true", help="take figures from finished results folders")
    ap.add_argument("--no-run", action="store_true", help="only reuse; list cases without results as not run")
    ap.add_argument("--write-doc", action="store_true", help="rewrite docs/paper_comparison.md")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds of the cases run now (default: each scenario's; shown in the table)")
    args = ap.parse_args(argv)
    runs = Path(args.runs)
    runs.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in CASES:
        chosen = not args.cases or any(c in case.key for c in args.cases)
        out = runs / case.key.replace("/", "__")
        m, note, cpu = None, "not run", float("nan")
        if chosen and not args.no_run:
            if args.duration is not None:
                case.overrides = [o for o in case.overrides if not o.startswith("simulation.duration=")] + [
                    f"simulation.duration={args.duration:g}"]
            m, note, cpu = run_case(case, runs, args.reuse)
        elif (out / "metrics.json").is_file() and (args.reuse or args.no_run):
            m, note, cpu = json.loads((out / "metrics.json").read_text()), f"reused {out.name}", _recorded_cpu(out)
        if m is None:
            text = "not run in this session" + (f"; documented before: {DOCUMENTED[case.key]}"
                                                if case.key in DOCUMENTED else "")
        else:
            try:
                text = figures(case, m, out)
            except Exception as exc:  # a figure problem never hides the others
                text = f"could not compute figures: {exc}"
            if m.get("sim_time_s") is not None:
                note += f", {m['sim_time_s']:.3g} s simulated"
            if math.isfinite(cpu):
                note += f", {cpu:.0f} s CPU"
                if m.get("sim_time_s"):
                    note += f", RTFcpu {m['sim_time_s'] / cpu:.2f}"
        met = goal_met(case, m)
        rows.append((case, text, note, met))
        print(f"{case.key:26s} | paper: {case.paper}\n{'':26s} | ours:  {text}\n{'':26s} | goal met: {met} ({note})",
              flush=True)
    if args.write_doc:
        import platform

        model = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                      if ln.startswith("model name")), platform.processor() or "cpu") \
            if Path("/proc/cpuinfo").is_file() else (platform.processor() or "cpu")
        import os

        machine = (f"{model}, {os.cpu_count()} cores (shared with other jobs while these runs ran), "
                   f"Python {platform.python_version()}")
        write_doc(rows, REPO / "docs" / "paper_comparison.md", machine)
        print(f"wrote {REPO / 'docs' / 'paper_comparison.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
