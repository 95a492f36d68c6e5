"""One fresh process's start to first step (issue 16 goal 3): prints one JSON line.

Usage: python benchmarks/startup_probe.py NAME  (the start-up cache is ``$MAGDRAKE_CACHE_DIR``)

Measured from the interpreter's start (the imports of pydrake and magdrake included) to the end
of the first plant step: ``imports``, ``load`` (the scenario file), ``build`` (diagram),
``init`` (Simulator construction, initial conditions, Initialize), ``step`` (one plant step), and
``total``, each as wall seconds and process CPU seconds (``*_cpu``); ``stages``: the build-stage
lines of ``magdrake run`` (wall).  The results folder and report of ``magdrake run`` are not
written (they come after the loop).  Uses only the public builders' API, so the same script
measures another tree (``PYTHONPATH=/other/tree``): ``scenarios.py --start-only --before``.
"""
from __future__ import annotations

import time

_W0, _C0 = time.perf_counter(), time.process_time()

import json  # noqa: E402
import sys  # noqa: E402

from pydrake.systems.analysis import ApplySimulatorConfig, Simulator  # noqa: E402

from magdrake.builders import build_simulation, set_initial_conditions  # noqa: E402
from magdrake.builders.stages import reporting_build_stages  # noqa: E402
from magdrake.scenario_io import load_scenario  # noqa: E402


def main(name: str) -> dict:
    out: dict = {"scenario": name, "stages": {}}
    marks = [(_W0, _C0)]

    def mark(key):
        w, c = time.perf_counter(), time.process_time()
        out[key], out[key + "_cpu"] = w - marks[-1][0], c - marks[-1][1]
        marks.append((w, c))

    mark("imports")
    s = load_scenario(name, ["simulation.duration=1.0"])
    mark("load")
    with reporting_build_stages(lambda n, sec: out["stages"].__setitem__(n, round(sec, 3))):
        sim = build_simulation(s, None)
    mark("build")
    simulator = Simulator(sim.diagram)
    ApplySimulatorConfig(s.simulator_config, simulator)
    root = simulator.get_mutable_context()
    set_initial_conditions(sim, root)
    simulator.Initialize()
    mark("init")
    simulator.AdvanceTo(s.plant_config.time_step)
    mark("step")
    out["total"], out["total_cpu"] = time.perf_counter() - _W0, time.process_time() - _C0
    sim.logger.close()
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])), flush=True)
