"""Run-time state lives in the Context (issue 15, points 3 and 4).

For each system that keeps run-time state (events, logs, recorded commands, PID and allocation
states) and for whole bundled diagrams: run a Simulator, reset its context, run again and get
identical outputs, logs, events and metrics; a plain output-port ``Eval`` adds no event; and a
Monte Carlo on one diagram (the sensor-noise seed is a parameter of the Context) gives what
fresh builds with those seeds give.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from magdrake.builders.field_sources import CoilSetSource
from magdrake.builders import build_simulation, set_initial_conditions
from magdrake.models.allocation import ElectromagnetAllocator
from magdrake.models.electromagnet import Electromagnet
from magdrake.runner import compute_metrics
from magdrake.scenario_io import load_scenario
from magdrake.systems.csv_logger import CsvLogger
from magdrake.systems.current_allocation import ElectromagnetAllocation
from magdrake.systems.events import gather_events, leaf_systems
from magdrake.systems.field_sources import ElectromagnetDrive
from magdrake.systems.sensor_array import MagneticSensorArray


def _reset(diagram, simulator):
    simulator.get_mutable_context().SetTimeStateAndParametersFrom(diagram.CreateDefaultContext())


def _events(diagram, root):
    return [e.as_dict() for e in gather_events(diagram, root)]


# ---------------------------------------------------------------------------------- systems
def _coils(limit=1.0):
    coils = [Electromagnet(center=np.array([0.1 * np.cos(a), 0.1 * np.sin(a), 0.0]),
                           axis=np.array([-np.cos(a), -np.sin(a), 0.0]), radius=0.03, turns=100, model="dipole")
             for a in np.linspace(0, 2 * np.pi, 4, endpoint=False)]
    return CoilSetSource("coils", coils, [limit] * 4, [f"c{j}" for j in range(4)])


def _source_diagram(tmp_path, command):
    src = _coils()
    b = DiagramBuilder()
    cmd = b.AddSystem(ConstantVectorSource(np.asarray(command, float)))
    arr = b.AddSystem(ElectromagnetDrive(src))
    b.Connect(cmd.get_output_port(), arr.get_input_port())
    log = b.AddSystem(CsvLogger(tmp_path / "ts.csv", [("currents", [f"i{j}_A" for j in range(4)])], rate=100.0))
    b.Connect(arr.get_output_port(), log.get_input_port(0))
    return b.Build(), arr, log


def test_output_eval_adds_no_event(tmp_path):
    """Evaluating the clipped-currents port of a saturated array adds no event."""
    diagram, arr, _ = _source_diagram(tmp_path, [3.0, 0, 0, 0])
    root = diagram.CreateDefaultContext()
    out = arr.get_output_port().Eval(arr.GetMyContextFromRoot(root))
    assert out[0] == 1.0
    assert _events(diagram, root) == []


def test_current_limited_source_and_csv_logger_reuse(tmp_path):
    """Saturation events (one per second) and the CSV rows of a run on a reset context are
    those of the first run (a shorter run: its prefix), and the file holds only the last run."""
    diagram, arr, log = _source_diagram(tmp_path, [3.0, 0, 0, 0])
    simulator = Simulator(diagram)
    runs = []
    for duration in (2.5, 1.05, 2.5):
        _reset(diagram, simulator)
        simulator.Initialize()
        simulator.AdvanceTo(duration)
        root = simulator.get_mutable_context()
        log.write_row(log.GetMyMutableContextFromRoot(root))  # the final row at the end time
        runs.append((_events(diagram, root), log.data(log.GetMyContextFromRoot(root)).copy()))
        rows = np.loadtxt(tmp_path / "ts.csv", delimiter=",", skiprows=1, ndmin=2)
        assert rows.shape == runs[-1][1].shape  # the file holds this run only
        np.testing.assert_allclose(rows, runs[-1][1], rtol=1e-9)
    (ev1, d1), (ev2, d2), (ev3, d3) = runs
    assert [e["kind"] for e in ev1] == ["saturation"] * 3 and [e["time"] for e in ev1] == [0.0, 1.0, 2.0]
    assert ev2 == ev1[:2] and ev3 == ev1
    assert d1.shape == (251, 5) and d2.shape == (106, 5)
    assert np.array_equal(d2, d1[:106]) and np.array_equal(d3, d1)


def test_electromagnet_allocation_reuse():
    """Currents, diagnostics and saturation events of the allocation are the same after a reset."""
    src = _coils(limit=0.05)
    alloc = ElectromagnetAllocator(src.limits, mode="field_force")
    b = DiagramBuilder()
    targets = b.AddSystem(ConstantVectorSource(np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])))
    poses = b.AddSystem(ConstantVectorSource(np.array([0.0, 0.0, 0.01, 1.0, 0.0, 0.0])))
    sys = b.AddSystem(ElectromagnetAllocation(src, alloc, 0.1, period=0.02, offset=0.0, field_magnitude=0.02))
    b.Connect(targets.get_output_port(), sys.GetInputPort("targets"))
    b.Connect(poses.get_output_port(), sys.GetInputPort("poses"))
    diagram = b.Build()
    simulator = Simulator(diagram)
    runs = []
    for duration in (2.5, 1.5, 2.5):
        _reset(diagram, simulator)
        simulator.Initialize()
        simulator.AdvanceTo(duration)
        root = simulator.get_context()
        c = sys.GetMyContextFromRoot(root)
        runs.append((_events(diagram, root), sys.GetOutputPort("currents").Eval(c).copy()))
    kinds = [e["kind"] for e in runs[0][0]]
    assert kinds.count("saturation") == 3 and kinds.count("actuation_rank") <= 1
    assert runs[1][0] == [e for e in runs[0][0] if e["time"] <= 1.5]
    assert runs[2][0] == runs[0][0]
    assert np.array_equal(runs[0][1], runs[2][1])


# ---------------------------------------------------------------------------- whole diagrams
def _scenario(name, duration, **sim):
    s = load_scenario(name)
    return dataclasses.replace(s, simulation=dataclasses.replace(s.simulation, duration=duration, **sim))


def _time_step(s):
    return s.plant_config.time_step if hasattr(s, "plant_config") else s.simulation.time_step


def _set_seed(sim, root, seed):
    """The sensor-noise seed of every sensor array, a parameter of the Context."""
    for s in leaf_systems(sim.diagram):
        if isinstance(s, MagneticSensorArray):
            s.set_noise_seed(s.GetMyMutableContextFromRoot(root), seed)


def _run(sim, simulator, seed=None, duration=None):
    """One run from the default context: (time series, events, metrics)."""
    _reset(sim.diagram, simulator)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    if seed is not None:
        _set_seed(sim, root, seed)
    simulator.Initialize()
    env = sim.handles.get("environment")
    duration = sim.scenario.simulation.duration if duration is None else duration
    n = 1 if env is None or not env.sheaths else max(1, int(math.ceil(duration / env.max_chunk)))
    pc = sim.plant.GetMyMutableContextFromRoot(root)
    for k in range(1, n + 1):
        simulator.AdvanceTo(duration * k / n)
        if env is not None and env.sheaths:
            env.between_chunks(pc)
    sim.logger.write_row(sim.logger.GetMyMutableContextFromRoot(root))  # the final row, as the runner
    for system in leaf_systems(sim.diagram):  # the command recorder's last tick, as the runner
        if hasattr(system, "finish_run"):
            system.finish_run(system.GetMyMutableContextFromRoot(root))
    data = sim.logger.data(sim.logger.GetMyContextFromRoot(root)).copy()
    metrics = compute_metrics(sim, data)
    mon = sim.handles.get("contact_monitor")
    if mon is not None:
        metrics["contact"] = mon.summary(mon.GetMyContextFromRoot(root), _time_step(sim.scenario))
    return data, _events(sim.diagram, root), metrics


@pytest.mark.parametrize("name,duration", [
    ("capsule_em_hover", 0.3),          # capsule, bounded coil allocation, saturation events
    ("case2_aortic_six_coils", 0.25),   # catheter, sensor array + EKF, rod controller, commands
])
def test_whole_diagram_run_reset_run(tmp_path, name, duration):
    """Run, reset, a shorter run (the first run's prefix), reset, run again (the first run)."""
    sim = build_simulation(_scenario(name, duration), tmp_path)
    simulator = Simulator(sim.diagram)
    d1, e1, m1 = _run(sim, simulator)
    d2, e2, _ = _run(sim, simulator, duration=duration / 2)
    rows = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", skip_header=1)
    assert rows.shape == d2.shape  # the file holds the last run only
    d3, e3, m3 = _run(sim, simulator)
    assert len(d1) > 10 and 0 < len(d2) < len(d1)
    assert np.array_equal(d2[:-1], d1[:len(d2) - 1], equal_nan=True)
    assert e2 == [e for e in e1 if e["time"] <= duration / 2]
    assert np.array_equal(d1, d3, equal_nan=True)
    assert e1 == e3
    assert repr(m1) == repr(m3)
    rows = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", skip_header=1)
    assert rows.shape == d3.shape
    if name.startswith("case2"):
        assert e1, "the six-coil case saturates at the start"
        cmd = (tmp_path / "commands.csv").read_text().splitlines()
        assert cmd[0].startswith("time_s,") and len(cmd) >= 2
        assert sum(1 for line in cmd if line.startswith("time_s")) == 1


@pytest.mark.slow
def test_monte_carlo_on_one_diagram_equals_fresh_builds(tmp_path):
    """Three sensor-noise seeds on one diagram give what three fresh builds with those seeds give."""
    seeds = (3, 11, 12345)
    base = _scenario("tracking_alone_stomach", 0.2)
    (tmp_path / "one").mkdir()
    sim = build_simulation(base, tmp_path / "one")
    simulator = Simulator(sim.diagram)
    one = [_run(sim, simulator, seed=s) for s in seeds]
    assert not np.array_equal(one[0][0], one[1][0], equal_nan=True)  # the seed matters
    for k, s in enumerate(seeds):
        fresh_s = dataclasses.replace(base, simulation=dataclasses.replace(base.simulation, random_seed=s))
        (tmp_path / f"fresh{k}").mkdir()
        fresh = build_simulation(fresh_s, tmp_path / f"fresh{k}")
        d, e, m = _run(fresh, Simulator(fresh.diagram))
        assert np.array_equal(one[k][0], d, equal_nan=True)
        assert one[k][1] == e
        assert repr(one[k][2]) == repr(m)
