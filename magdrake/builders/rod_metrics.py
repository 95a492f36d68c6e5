"""Per-rod metrics of a run (``metrics.json``): bending, deviation, insertion, tip wrench,
targets reached, path and tracking errors.

Split out of :mod:`magdrake.builders.rods` (which re-exports :func:`rod_metrics`)."""
from __future__ import annotations

import numpy as np

__all__ = ["rod_metrics"]


def _first_crossing(t, d, radius):
    idx = np.flatnonzero(d <= radius)
    return (True, float(t[idx[0]])) if idx.size else (False, None)


def rod_metrics(sim, data: np.ndarray, columns: list[str]) -> dict:
    """Per rod: bending, deviation, insertion, tip wrench, targets reached and path errors.

    ``max_bending_deg``: largest angle between the tip heading and the reference direction;
    ``max_deviation_deg``: largest angle between the field at the tip magnet and the tip heading
    (rows with a field); targets: reached when the logged tip came within ``target_radius``
    (first time), with the closest approach and the anatomy's required deflection; for a
    tracked rod ``tracking`` (eqs. 1-3 of the estimate against the true pose of the tracked
    magnet: ``position_rms_m``, ``position_max_m``, ``orientation_rms_deg``,
    ``orientation_max_deg``, and ``closed_loop``).  Closes the
    command recording (the run is over when metrics are computed).
    """
    wiring = sim.handles.get("rods")
    out = {}
    if wiring is None:
        return out
    if wiring.recorder is not None:
        wiring.recorder.close()
    col = {c: i for i, c in enumerate(columns)}
    t = data[:, 0] if len(data) else np.zeros(0)

    def get(names):
        return data[:, [col[c] for c in names]]

    for n in wiring.setup.handles:
        e: dict = {}
        if not len(data):
            out[n] = e
            continue
        bend = data[:, col[f"{n}.bending_deg"]]
        dev = data[:, col[f"{n}.deviation_deg"]]
        ins = data[:, col[f"{n}.insertion_m"]]
        tip = get([f"{n}.tip_{c}_m" for c in "xyz"])
        k = int(np.nanargmax(bend))
        e["max_bending_deg"] = float(bend[k])
        e["max_bending_time_s"] = float(t[k])
        e["max_deviation_deg"] = float(np.nanmax(dev)) if np.any(np.isfinite(dev)) else None
        e["final_bending_deg"] = float(bend[-1])
        e["max_insertion_m"] = float(np.max(ins))
        e["final_insertion_m"] = float(ins[-1])
        e["final_tip_position_m"] = tip[-1].tolist()
        mname = wiring.magnet_names.get(n)
        if mname is not None and f"{mname}.torque_x_Nm" in col:
            e["max_tip_torque_Nm"] = float(np.max(np.linalg.norm(get([f"{mname}.torque_{c}_Nm" for c in "xyz"]), axis=1)))
            e["max_tip_force_N"] = float(np.max(np.linalg.norm(get([f"{mname}.force_{c}_N" for c in "xyz"]), axis=1)))
            e["max_tip_field_T"] = float(np.nanmax(data[:, col[f"{n}.tip_field_T"]]))
        if n == wiring.controlled and wiring.targets:
            targets, reached = {}, []
            for name, (p, defl) in wiring.targets.items():
                d = np.linalg.norm(tip - p, axis=1)
                ok, when = _first_crossing(t, d, wiring.target_radius)
                targets[name] = {"reached": ok, "time_s": when, "min_distance_m": float(np.min(d)),
                                 "required_deflection_deg": defl}
                if ok:
                    reached.append(name)
            e["targets"] = targets
            e["targets_reached"] = reached
            e["n_targets_reached"] = len(reached)
            e["target_radius_m"] = wiring.target_radius
        if n == wiring.controlled:
            hd = get([f"{n}.desired_heading_{c}" for c in "xyz"])
            h = get([f"{n}.tip_heading_{c}" for c in "xyz"])
            from ..systems.rod import angle_deg

            err = angle_deg(h, hd)
            e["heading_error_rms_deg"] = float(np.sqrt(np.mean(err**2)))
            e["heading_error_max_deg"] = float(np.max(err))
            e["allocation_mode"] = wiring.mode
        if f"{n}.estimated_x_m" in col and f"{n}.magnet_x_m" in col:
            # Magnetic tracking (paper section IV): estimate vs the true pose of the tracked magnet.
            from ..analysis.metrics import tracking_block

            sampled = f"{n}.sampled_x_m" in col
            tr = tracking_block(get([f"{n}.estimated_{c}_m" for c in "xyz"]),
                                get([f"{n}.estimated_heading_{c}" for c in "xyz"]),
                                get([f"{n}.magnet_{c}_m" for c in "xyz"]), get([f"{n}.magnet_dir_{c}" for c in "xyz"]),
                                get([f"{n}.sampled_{c}_m" for c in "xyz"]) if sampled else None,
                                get([f"{n}.sampled_heading_{c}" for c in "xyz"]) if sampled else None)
            if tr:
                e["tracking"] = tr
                e["tracking"]["closed_loop"] = bool(wiring.setup.close_loop)
        if n == wiring.controlled and wiring.path is not None:
            s = np.clip(ins - wiring.path_q_ref, 0.0, wiring.path.total_length)
            moving = ins - wiring.path_q_ref > 0
            grid = wiring.path.position_at_arclength(np.linspace(0, wiring.path.total_length,
                                                                 max(int(wiring.path.total_length / 2e-4), 2)))
            lat = np.array([np.min(np.linalg.norm(grid - p, axis=1)) for p in tip])
            lat = lat[moving] if np.any(moving) else lat
            e["path_length_m"] = float(wiring.path.total_length)
            e["path_completed"] = bool(s[-1] >= wiring.path.total_length - 1e-6)
            e["lateral_error_rms_m"] = float(np.sqrt(np.mean(lat**2)))
            e["lateral_error_max_m"] = float(np.max(lat))
        out[n] = e
    return out
