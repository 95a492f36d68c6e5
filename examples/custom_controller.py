"""Your own controller on a magdrake station, built by hand with Drake's DiagramBuilder.

A capsule levitated by eight cored electromagnets (the bundled ``capsule_em_hover``).  The
built-in controller is a position PID (paper eq. 26).  Here a LeafSystem of ours replaces it: a
PD law on a velocity estimated by a first-order filter of the position, with the weight fed
forward,

    f* = k_p (p* - p) + k_d (v* - v_hat) + m |g| e_up,   |f*| <= f_max,
    v_hat <- v_hat + (T / (T + tau)) ((p - p_prev) / T - v_hat),

and the open-loop heading target b_hat* = heading* (eq. 25).  Its output ``targets`` goes to
the built-in current allocation (bounded least squares over the eight coils, eq. 27); all its
run-time state (previous position, filtered velocity, targets) is discrete state in the Context.

Run from the repository root::

    .venv/bin/python examples/custom_controller.py            # both controllers, side by side
    .venv/bin/python examples/custom_controller.py --plot errors.png

The same controller plugs into a scenario file without any Python: see
``examples/capsule_em_hover_custom.yaml`` (``controller: !PythonSystem {factory:
"examples/custom_controller.py:make", ...}``), run with ``magdrake run``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from magdrake import (add_capsule_controller, add_logging, add_open_loop_commands, add_trajectories, build_station,
                      load_scenario, set_initial_conditions)
from magdrake.builders import Simulation


class PDForceController(LeafSystem):
    """PD position control with a filtered velocity estimate and gravity feed-forward.

    Ports: inputs ``poses`` (6: p (m), unit heading; world) and ``desired_<robot>`` (9: p* (m),
    v* (m/s), unit heading*); output ``targets`` (6: heading* (unit), f* (N)), the rows of the
    current allocation.  State: [p_prev (3), v_hat (3), targets (6), started (1)], updated at
    ``period``.
    """

    def __init__(self, robot: str, mass: float, gravity, *, kp, kd, tau: float, period: float, max_force: float):
        super().__init__()
        self._kp, self._kd = np.asarray(kp, float), np.asarray(kd, float)
        self._tau, self._T, self._fmax = float(tau), float(period), float(max_force)
        g = np.asarray(gravity, float)
        self._weight = mass * np.linalg.norm(g) * (-g / np.linalg.norm(g))
        self._poses = self.DeclareVectorInputPort("poses", 6)
        self._desired = self.DeclareVectorInputPort(f"desired_{robot}", 9)
        self._state = self.DeclareDiscreteState(13)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("targets", 6, self._output, prerequisites_of_calc={self.xd_ticket()})
        # the built-in allocation reads the first three rows as a heading and asks for 5 mT
        self.allocation_settings = dict(orientation="open_loop", field_magnitude=0.005, max_force=max_force)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        pose, desired = self._poses.Eval(context), self._desired.Eval(context)
        p = pose[:3]
        if x[12] == 0.0:  # first sample: no velocity yet
            v_hat = np.zeros(3)
        else:
            a = self._T / (self._T + self._tau)
            v_hat = x[3:6] + a * ((p - x[0:3]) / self._T - x[3:6])
        f = self._kp * (desired[:3] - p) + self._kd * (desired[3:6] - v_hat) + self._weight
        n = np.linalg.norm(f)
        if n > self._fmax:
            f *= self._fmax / n
        heading = desired[6:9] / np.linalg.norm(desired[6:9])
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([p, v_hat, heading, f, [1.0]]))

    def _output(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[6:12])


def make(station, scenario, *, kp=(2.0, 2.0, 2.0), kd=(0.15, 0.15, 0.15), tau=0.01, max_force=0.2):
    """Factory for ``!PythonSystem`` (called as ``make(station, scenario, **params)``)."""
    (name, handle), = [(n, h) for n, h in station.robots.items()]
    return PDForceController(name, handle.spec.mass, scenario.simulation.gravity, kp=kp, kd=kd, tau=tau,
                             period=1.0 / scenario.simulation.control_rate, max_force=max_force)


def build(scenario, controller=None):
    """The diagram by hand: a station, a trajectory, a controller (``controller(station, scenario)``
    or the built-in PID), the built-in current allocation, open-loop commands for the rest, a log."""
    builder = DiagramBuilder()
    station = build_station(scenario)
    builder.AddSystem(station.diagram)
    models, desired = add_trajectories(builder, station, scenario)
    # system=None: the scenario's controller; else our LeafSystem, matched by port name, with the
    # built-in allocation after it
    system = None if controller is None else controller(station, scenario)
    loop = add_capsule_controller(builder, station, scenario, trajectories=models, desired_ports=desired,
                                  system=system)
    add_open_loop_commands(builder, station, loop.command_ports)
    logger, _ = add_logging(builder, station, out_dir=None, desired_ports=desired, loop=loop)
    diagram = builder.Build()
    return Simulation(scenario, diagram, station.plant, station.scene_graph, station.robots, station.wrench, logger,
                      station.events, models, station.arms, station.arm_q0, {}, station)


def run(sim, duration):
    simulator = Simulator(sim.diagram)
    context = simulator.get_mutable_context()
    set_initial_conditions(sim, context)
    simulator.Initialize()
    cpu0 = time.process_time()
    simulator.AdvanceTo(duration)
    cpu = time.process_time() - cpu0
    data = sim.logger.data(sim.logger.GetMyContextFromRoot(context))
    cols = sim.logger.columns
    t = data[:, 0]
    p = data[:, [cols.index(f"capsule.{c}_m") for c in "xyz"]]
    pd = data[:, [cols.index(f"capsule.desired_{c}_m") for c in "xyz"]]
    currents = data[:, [k for k, c in enumerate(cols) if c.startswith("coils.") and c.endswith("_A")]]
    return t, np.linalg.norm(p - pd, axis=1), currents, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=1.0, help="simulated time (s)")
    ap.add_argument("--plot", help="write a PNG of both position errors")
    args = ap.parse_args(argv)
    scenario = load_scenario("capsule_em_hover")
    rows = []
    for label, ctrl in (("built-in PID", None), ("PD + filtered velocity (ours)", make)):
        t, err, currents, cpu = run(build(scenario, ctrl), args.duration)
        settled = t >= 0.5 * args.duration
        rows.append((label, t, err))
        print(f"{label:32s} position error RMS {1e3 * np.sqrt(np.mean(err ** 2)):.3f} mm, max {1e3 * err.max():.3f} mm, "
              f"second half RMS {1e3 * np.sqrt(np.mean(err[settled] ** 2)):.3f} mm; "
              f"largest current {np.abs(currents).max():.2f} A; RTFcpu {args.duration / cpu:.2f}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.5))
        for label, t, err in rows:
            ax.plot(t, 1e3 * err, label=label)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("position error [mm]")
        ax.set_title("capsule_em_hover: built-in PID vs our controller")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
