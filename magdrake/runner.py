"""Run a scenario and write its results folder.

Every run writes to ``out_dir``:
  - ``scenario.yaml``: the fully resolved scenario (written before the simulation starts);
  - ``timeseries.csv``: time and named signal columns (SI units in the names), flushed row by
    row as the run goes;
  - ``metrics.json`` (written atomically: a temporary file, then a rename): ``status``,
    ``message``, ``sim_time_s``, ``wall_time_s``, ``realtime_factor``, per robot the control
    errors of eqs. 1-3 where a desired pose exists, and ``events`` (time, kind, detail).

``status`` is one of :data:`STATUSES`: "ok"; "diverged" (non-finite state or solver failure);
"left_workspace" (a robot farther than ``simulation.workspace_radius`` from the origin);
"estimator_stalled" (a magnetic-tracking estimator made no update for a while, e.g. every sensor
dead); "interrupted" (SIGINT or SIGTERM: the run stops at the next step, and ``sim_time_s`` is
the time reached); "failed" (any other error).  The run stops at the first non-"ok" status and
keeps what it logged.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np

from . import scenario as sc
from .analysis.metrics import pose_error_stats
from .scenario_io import scenario_to_yaml
from .systems.events import Event, gather_events, leaf_systems

#: Every value ``metrics.json``'s ``status`` takes.
STATUSES = ("ok", "diverged", "left_workspace", "estimator_stalled", "interrupted", "failed")

#: Event kinds that end a run, and the status they give it.
STOPPING_EVENTS = {"tracking_stalled": "estimator_stalled"}

#: Process exit codes of an interrupted run, by signal (128 + the signal number).
SIGNAL_EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


class RunInterrupted(BaseException):
    """A signal arrived while the diagram was being built (or a second one during the loop)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


@contextlib.contextmanager
def _signals_recorded(state: dict):
    """SIGINT and SIGTERM are recorded in ``state["signal"]`` while the body runs.

    While ``state["defer"]`` is true (the simulation loop, the final writes) the handler only
    records the signal, and the loop stops at the next step; otherwise (the build) it raises
    :class:`RunInterrupted` at once, as does a second signal.  Outside the main thread (a Dask
    worker, a notebook thread) signals cannot be caught and nothing is installed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        first = "signal" not in state
        state.setdefault("signal", int(signum))
        if not (state.get("defer") and first):
            raise RunInterrupted(signum)

    old = {sig: signal.signal(sig, handler) for sig in SIGNAL_EXIT_CODES}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _finite_monitor(sim, root_context, state: dict):
    """A simulator monitor: stop cleanly on a non-finite plant state or a workspace exit."""
    from pydrake.systems.framework import EventStatus

    plant = sim.plant
    radius = sim.scenario.simulation.workspace_radius

    counter = [0]
    ok = EventStatus.Succeeded()

    def monitor(context):
        if "signal" in state:  # SIGINT / SIGTERM: stop at this step (see _signals_recorded)
            return EventStatus.ReachedTermination(sim.diagram, "interrupted")
        # Every 10th step (a NaN stays NaN, a capsule leaves slowly): the check costs ~30 us a step.
        counter[0] += 1
        if counter[0] % 10:
            return ok
        pc = plant.GetMyContextFromRoot(context)
        x = plant.GetPositionsAndVelocities(pc)
        if not np.all(np.isfinite(x)):
            state["diverged"] = f"non-finite plant state at t = {context.get_time():.6g} s"
            return EventStatus.ReachedTermination(sim.diagram, state["diverged"])
        for name, h in sim.robots.items():
            p = plant.EvalBodyPoseInWorld(pc, h.body).translation()
            if np.linalg.norm(p) > radius:
                state["left_workspace"] = (f"robot '{name}' left the workspace at t = {context.get_time():.6g} s "
                                           f"(|p| = {np.linalg.norm(p):.3g} m > simulation.workspace_radius = "
                                           f"{radius} m)")
                state.setdefault("run_events", []).append(Event(context.get_time(), "workspace", state["left_workspace"]))
                return EventStatus.ReachedTermination(sim.diagram, state["left_workspace"])
        return ok

    return monitor


def compute_metrics(sim, data: np.ndarray) -> dict:
    """Per-robot control errors (eqs. 1-3) from the logged rows.

    Orientation error: the angle between the magnet moment direction and the desired heading;
    for a rolling capsule (controller.kind 'rolling') the angle between the capsule's long axis
    and the commanded rotation axis n x heading* (as lines, sign-free).
    """
    cols = {c: i for i, c in enumerate(sim.logger.columns)}
    rolling = getattr(sim.scenario.controller, "kind", "") == "rolling"
    g = np.asarray(sim.scenario.simulation.gravity, float)
    up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])
    out = {}
    for name in sim.robots:
        entry = {}
        get = lambda keys: data[:, [cols[f"{name}.{k}"] for k in keys]]
        if name in sim.trajectories and len(data):
            from .analysis.metrics import settle_time

            t_s = settle_time(sim.scenario.metrics.settle_time_s, getattr(sim.trajectories[name], "start_time", 0.0))
            window = dict(time=data[:, 0], settle_time_s=t_s)
            p = get(["x_m", "y_m", "z_m"])
            p_des = get(["desired_x_m", "desired_y_m", "desired_z_m"])
            h_des = get(["desired_heading_x", "desired_heading_y", "desired_heading_z"])
            if rolling:
                axis = get(["axis_x", "axis_y", "axis_z"])
                ref = np.cross(up, h_des)
                sign = np.sign(np.einsum("ij,ij->i", axis, ref))
                sign[sign == 0] = 1.0
                stats = pose_error_stats(p, p_des, axis * sign[:, None], ref, **window)
            else:
                stats = pose_error_stats(p, p_des, get(["heading_x", "heading_y", "heading_z"]), h_des, **window)
            entry.update({k: stats[k] for k in ("position_rms_m", "position_max_m",
                                                 "orientation_rms_deg", "orientation_max_deg")})
            entry["settle_time_s"] = t_s  # the max values are over t >= settle_time_s
            end = getattr(sim.trajectories[name], "end_time", 0.0)
            entry["trajectory_end_time_s"] = float(end)
            entry["trajectory_completed"] = bool(data[-1, 0] >= end)
        if f"{name}.estimated_x_m" in cols and len(data):  # tracking, with or without control
            from .analysis.metrics import tracking_block

            sampled = f"{name}.sampled_x_m" in cols
            entry["tracking"] = tracking_block(
                get(["estimated_x_m", "estimated_y_m", "estimated_z_m"]),
                get(["estimated_heading_x", "estimated_heading_y", "estimated_heading_z"]),
                get(["x_m", "y_m", "z_m"]), get(["heading_x", "heading_y", "heading_z"]),
                get(["sampled_x_m", "sampled_y_m", "sampled_z_m"]) if sampled else None,
                get(["sampled_heading_x", "sampled_heading_y", "sampled_heading_z"]) if sampled else None)
        if len(data):
            entry["final_position_m"] = data[-1, [cols[f"{name}.{k}"] for k in ("x_m", "y_m", "z_m")]].tolist()
        out[name] = entry
    if "rods" in sim.handles:
        from .builders.rods import rod_metrics

        out.update(rod_metrics(sim, data, sim.logger.columns))
    return out


def _clean(obj):
    """JSON-safe: NaN/inf become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def write_json(path: Path, obj) -> None:
    """Write ``obj`` as JSON atomically: a temporary file beside ``path``, flushed to disk, then
    renamed over ``path``, so a reader (or a killed run) sees the old file or the new, whole."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def run_scenario(scenario: sc.Scenario, out_dir: Path, *, meshcat=None, quiet: bool = True,
                 progress=None, stage=None, live_plots=None) -> dict:
    """Simulate ``scenario``, writing the results folder; returns the metrics dict.

    ``out_dir`` is created if needed (see :func:`magdrake.results_folder.prepare_results_folder`
    for the command line's refusal of a used folder).  In the main thread, SIGINT and SIGTERM
    end the run cleanly with status "interrupted" and ``metrics["signal"]`` set (see
    :func:`_signals_recorded`); the caller maps it to an exit code with :data:`SIGNAL_EXIT_CODES`.
    ``progress(t, duration, wall)`` is called at the loop's start (t = 0, wall = 0) and between
    chunks of the loop (``wall``: wall-clock s since the loop started); ``stage(text)`` with a
    line for each stage of the build and its time (:mod:`magdrake.builders.stages`).
    ``live_plots``: a :class:`magdrake.live_plots.LivePlotServer` (or any object with
    ``set_series`` / ``push``) the run's live plot rows go to (with a Meshcat view only).
    """
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator

    from .builders import build_simulation, count_leaf_systems, set_initial_conditions
    from .builders.stages import reporting_build_stages

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics: dict = {"scenario": scenario.name, "status": "failed", "message": "", "sim_time_s": 0.0,
                     "wall_time_s": 0.0, "realtime_factor": None, "robots": {}, "events": []}
    sim = None
    sim_context = None
    state: dict = {}
    wall0 = time.perf_counter()
    with _signals_recorded(state):
        try:
            # Written once the signal handlers are in place: from then on a signal leaves metrics.json.
            (out_dir / "scenario.yaml").write_text(scenario_to_yaml(scenario))
            with reporting_build_stages(lambda name, sec: stage(f"{name}: {sec:.2f} s") if stage else None):
                sim = build_simulation(scenario, out_dir, meshcat=meshcat, live_plots=live_plots)
            if stage is not None:
                stage(f"  = {count_leaf_systems(sim.diagram)} systems, {sim.plant.num_positions()} plant positions")
            t_init = time.perf_counter()
            simulator = Simulator(sim.diagram)
            ApplySimulatorConfig(scenario.simulator_config, simulator)
            root = simulator.get_mutable_context()
            sim_context = root
            set_initial_conditions(sim, root)
            simulator.set_monitor(_finite_monitor(sim, root, state))
            simulator.Initialize()
            metrics["build_time_s"] = time.perf_counter() - wall0
            if stage is not None:
                stage(f"initial state (simulator, initial allocation): {time.perf_counter() - t_init:.2f} s")
                stage(f"built in {metrics['build_time_s']:.2f} s; simulating {scenario.simulation.duration:g} s")
            state["defer"] = True
            if "signal" in state:  # arrived between the build and the loop
                raise RunInterrupted(state["signal"])
            sim_wall0 = time.perf_counter()
            status, message = _simulate(sim, simulator, root, state, progress, wall0)
            if status == "ok":
                sim.logger.write_row(sim.logger.GetMyMutableContextFromRoot(root))  # final row at the end time
            metrics["status"], metrics["message"] = status, message
            sim_wall = time.perf_counter() - sim_wall0
            metrics["simulate_wall_time_s"] = sim_wall
            metrics["realtime_factor"] = root.get_time() / sim_wall if sim_wall > 0 else None
        except RunInterrupted:
            state["defer"] = True
            metrics["status"] = "interrupted"
        except Exception as exc:
            state["defer"] = True
            metrics["status"] = "failed"
            metrics["message"] = f"{type(exc).__name__}: {exc}"
            if sim is None:
                raise
        finally:
            state["defer"] = True
            if sim_context is not None:
                metrics["sim_time_s"] = sim_context.get_time()
            if "signal" in state:
                name = signal.Signals(state["signal"]).name
                metrics["status"] = "interrupted"
                metrics["signal"] = name
                where = ("during the build" if sim_context is None or "build_time_s" not in metrics
                         else f"at t = {metrics['sim_time_s']:.6g} s")
                metrics["message"] = (f"interrupted by {name} {where}; the results up to then are kept")
            wall = time.perf_counter() - wall0
            metrics["wall_time_s"] = wall
            if sim is not None:
                _finish(sim, sim_context, scenario, metrics, out_dir, state)
            write_json(out_dir / "metrics.json", metrics)
    return metrics


def _simulate(sim, simulator, root, state: dict, progress, wall0) -> tuple[str, str]:
    """Advance to the scenario's duration in chunks; returns ``(status, message)``."""
    scenario = sim.scenario
    duration = scenario.simulation.duration
    chunk = max(duration / 100.0, scenario.plant_config.time_step)
    env = sim.handles.get("environment")
    if env is not None and env.sheaths:  # the sheath lock is updated between chunks
        chunk = min(chunk, env.max_chunk)
    plant_context = sim.plant.GetMyMutableContextFromRoot(root)
    t = 0.0
    loop0 = time.perf_counter()
    if progress is not None:  # the loop starts: progress rates count from here (the build excluded)
        progress(0.0, duration, 0.0)
    while t < duration - 1e-12:
        t = min(t + chunk, duration)
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected below
                simulator.AdvanceTo(t)
        except RunInterrupted:
            raise
        except Exception as exc:
            # A solver failure, or a model evaluated on a state that has blown up, is a
            # divergence; any other exception is a failure of the run.
            pc = sim.plant.GetMyContextFromRoot(root)
            blown = not np.all(np.isfinite(sim.plant.GetPositionsAndVelocities(pc)))
            if blown or isinstance(exc, RuntimeError):
                return "diverged", (f"{'non-finite state' if blown else 'solver failure'} at "
                                    f"t = {root.get_time():.6g} s: {exc}")
            return "failed", f"{type(exc).__name__} at t = {root.get_time():.6g} s: {exc}"
        if "signal" in state:
            return "interrupted", ""
        if "diverged" in state:
            return "diverged", state["diverged"]
        if "left_workspace" in state:
            return "left_workspace", state["left_workspace"]
        for e in gather_events(sim.diagram, root):
            if e.kind in STOPPING_EVENTS:
                return STOPPING_EVENTS[e.kind], f"t = {e.time:.6g} s: {e.detail}"
        if env is not None and env.sheaths:
            env.between_chunks(plant_context)
        if progress is not None:
            progress(root.get_time(), duration, time.perf_counter() - loop0)
    return "ok", ""


def run_events(sim, root_context, state: dict | None = None) -> list:
    """The run's events, in order: the build-time ones (``sim.events``), then those of the run,
    gathered from the systems' Context state (and the run loop's own, e.g. a workspace exit)."""
    during = [] if root_context is None else gather_events(sim.diagram, root_context)
    during = sorted(during + list((state or {}).get("run_events", [])), key=lambda e: e.time)
    return list(sim.events.events) + during


def _finish(sim, sim_context, scenario, metrics: dict, out_dir: Path, state: dict | None = None) -> None:
    """Close the log, compute the metrics and save the replay; never loses the run."""
    if sim_context is not None:  # sinks that record the last control tick at the end (command recorder)
        for system in leaf_systems(sim.diagram):
            if hasattr(system, "finish_run"):
                system.finish_run(system.GetMyMutableContextFromRoot(sim_context))
    sim.logger.close()
    try:
        data = (sim.logger.data(sim.logger.GetMyContextFromRoot(sim_context)) if sim_context is not None
                else np.zeros((0, len(sim.logger.columns))))
        metrics["robots"] = compute_metrics(sim, data)
        mon = sim.handles.get("contact_monitor")
        if mon is not None and sim_context is not None:
            for name, c in mon.summary(mon.GetMyContextFromRoot(sim_context), scenario.plant_config.time_step).items():
                metrics["robots"].setdefault(name, {}).update(c)
        rods = sim.handles.get("rods")  # rod_control.input 'navigator': its per-target report, from the Context
        nav = getattr(rods, "source", None)
        from .systems.rod.navigator import NavigatorCommandSource

        if sim_context is not None and isinstance(nav, NavigatorCommandSource) and rods.targets:
            metrics["robots"].setdefault(rods.controlled, {})["navigator"] = nav.report(
                nav.GetMyContextFromRoot(sim_context))
        tm = getattr(sim.handles.get("environment"), "tissue_monitor", None)  # FEM tissue
        if tm is not None and sim_context is not None:
            metrics["tissue"] = tm.summary(tm.GetMyContextFromRoot(sim_context))
    except Exception as exc:  # never lose the run over a metrics problem
        metrics["events"].append({"time": metrics["sim_time_s"], "kind": "metrics",
                                  "detail": f"could not compute metrics: {exc}"})
    viz = sim.handles.get("viz")
    if viz is not None and viz.recording:  # outputs.replay: the Meshcat recording as replay.html
        try:
            if viz.tissue is not None and sim_context is not None:  # the FEM tissue at the end of the run
                viz.tissue.ForcedPublish(viz.tissue.GetMyContextFromRoot(sim_context))
            viz.save_replay(out_dir / "replay.html")
        except Exception as exc:  # never lose the run over the replay
            metrics["events"].append({"time": metrics["sim_time_s"], "kind": "replay",
                                      "detail": f"could not write replay.html: {exc}"})
    metrics["events"] = [e.as_dict() for e in run_events(sim, sim_context, state)] + metrics["events"]
