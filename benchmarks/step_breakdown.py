"""Where a plant step's wall time goes: Drake C++ against each Python system, per scenario.

Usage: python benchmarks/step_breakdown.py [--duration S] [--repeat N] [NAME ...]

For each scenario (default: the capsule scenarios), headless, side by side in one run:

1. a plain run (``run_scenario``, nothing instrumented): wall time per plant step, the
   real-time factor RTF = simulated time / simulation wall time, and RTFcpu = simulated time /
   process CPU time of the loop (steadier than RTF when other jobs share the machine);
2. an instrumented run of the same scenario: every Python callback Drake calls (output-port
   calcs, discrete/unrestricted update and publish events of the magdrake LeafSystems, and the
   runner's per-step simulator monitor) is wrapped in a timer, and so is every
   ``InputPort.Eval`` made from Python.  Times are *exclusive* (a nested callback's time is
   charged to the nested system only), so in that run

     instrumented wall = Drake + sum over systems of Python self time + Eval time

   * ``Drake``: wall time outside every Python callback: the plant's discrete step (contact
     geometry queries, the SAP solve, kinematics and dynamics), SceneGraph, the C++ systems
     (force multiplexer) and the simulator's event dispatch;
   * ``<System>``: the Python time of that system's callbacks (the timers' bookkeeping inside
     the timed intervals lands here; ``timer overhead`` is its estimate from a no-op);
   * ``Eval``: time inside ``InputPort.Eval`` calls made from Python, excluding nested Python
     callbacks: the upstream C++ computation (e.g. the plant's ContactResults, or the body-pose
     cache, which the plant's next step would need anyway) plus the pybind conversion of the
     value (a ``list[RigidTransform]`` of every body for ``body_poses``).

The columns of the first table: ``wall/step`` of the plain run; ``Drake`` from the instrumented
run; ``Python`` = plain wall - Drake.  The Drake-only bound is the RTF if the Python time were
zero, ``RTF_bound = sim time / Drake``, printed as a range: the low end counts the part of the
wrappers' call cost that falls outside the timed intervals as Drake (Drake errs high); the high
end uses Drake = plain wall - (instrumented Python - the no-op timer cost), which charges all
other instrumentation cost to Python (Drake errs low).  The C++ part of ``Eval`` is credited to
Python in both.  Where Drake dominates (the stomach scenarios) the two ends agree within a few
percent; where it is a small share (a lone capsule in coils) the range is wide and the
per-system figures carry the instrumentation's overhead.

Repeat runs (``--repeat``) keep the fastest plain run and the fastest instrumented run per
scenario, which suppresses noise from other processes on the machine.
"""
from __future__ import annotations

import argparse
import functools
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import InputPort, LeafSystem

from magdrake.runner import run_scenario
from magdrake.scenario_io import bundled_scenarios, load_scenario

try:  # the scenario lists and the CPU clock, shared with scenarios.py
    from bench_common import CAPSULE_SCENARIOS, CpuClock
except ImportError:  # pragma: no cover - run from elsewhere
    from benchmarks.bench_common import CAPSULE_SCENARIOS, CpuClock


def capsule_scenarios() -> list[str]:
    """The capsule scenarios of the scenario benchmark (bench_common.CAPSULE_SCENARIOS)."""
    return list(CAPSULE_SCENARIOS)


# LeafSystem.Declare* methods that take a Python callback: name -> (positional index, keyword).
_CALLBACK_ARGS = {
    "DeclareVectorOutputPort": (2, "calc"),
    "DeclareAbstractOutputPort": (2, "calc"),
    "DeclarePeriodicDiscreteUpdateEvent": (2, "update"),
    "DeclarePeriodicUnrestrictedUpdateEvent": (2, "update"),
    "DeclarePeriodicPublishEvent": (2, "publish"),
    "DeclarePerStepDiscreteUpdateEvent": (0, "update"),
    "DeclarePerStepUnrestrictedUpdateEvent": (0, "update"),
    "DeclarePerStepPublishEvent": (0, "publish"),
    "DeclareForcedDiscreteUpdateEvent": (0, "update"),
    "DeclareForcedUnrestrictedUpdateEvent": (0, "update"),
    "DeclareForcedPublishEvent": (0, "publish"),
    "DeclareInitializationDiscreteUpdateEvent": (0, "update"),
    "DeclareInitializationUnrestrictedUpdateEvent": (0, "update"),
    "DeclareInitializationPublishEvent": (0, "publish"),
}


class Timers:
    """Exclusive wall time and call counts per key, with a stack for nested callbacks."""

    def __init__(self):
        self.self_time = defaultdict(float)
        self.calls = defaultdict(int)
        self._stack = []  # [key, start, child time]
        self.active = False

    def call(self, key, fn, *args):
        """fn(*args), its exclusive time charged to ``key``."""
        clock = time.perf_counter
        stack = self._stack
        frame = [key, clock(), 0.0]
        stack.append(frame)
        try:
            return fn(*args)
        finally:
            stack.pop()
            elapsed = clock() - frame[1]
            self.self_time[key] += elapsed - frame[2]
            self.calls[key] += 1
            if stack:
                stack[-1][2] += elapsed

    def wrap(self, key, fn):
        call = self.call

        @functools.wraps(fn)
        def timed(*args):
            if not self.active:
                return fn(*args)
            return call(key, fn, *args)

        return timed

    def current_system(self):
        return self._stack[-1][0][0] if self._stack else "(runner)"


def _overhead_per_call(timers: Timers, n: int = 20000) -> float:
    """Seconds a wrapped call adds (timer bookkeeping), measured on a no-op."""
    t = Timers()
    t.active = True
    f = t.wrap(("x", "x"), lambda: None)
    g = lambda: None  # noqa: E731
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    t1 = time.perf_counter()
    for _ in range(n):
        g()
    t2 = time.perf_counter()
    return max(0.0, ((t1 - t0) - (t2 - t1)) / n)


class Instrument:
    """Context manager patching LeafSystem.Declare*, InputPort.Eval and Simulator.set_monitor."""

    def __init__(self, timers: Timers):
        self.t = timers
        self._saved = []

    def __enter__(self):
        t = self.t
        for name, (pos, kw) in _CALLBACK_ARGS.items():
            orig = getattr(LeafSystem, name)

            def declare(sys_, *args, _orig=orig, _pos=pos, _kw=kw, _name=name, **kwargs):
                label = args[0] if "OutputPort" in _name and args and isinstance(args[0], str) else _name[7:]
                key = (type(sys_).__name__, str(label))
                if _kw in kwargs:
                    kwargs[_kw] = t.wrap(key, kwargs[_kw])
                elif len(args) > _pos and callable(args[_pos]):
                    args = list(args)
                    args[_pos] = t.wrap(key, args[_pos])
                return _orig(sys_, *args, **kwargs)

            self._saved.append((LeafSystem, name, orig))
            setattr(LeafSystem, name, declare)

        orig_eval = InputPort.Eval

        def eval_(port, context):
            if not t.active:
                return orig_eval(port, context)
            return t.call((t.current_system(), "Eval"), orig_eval, port, context)

        self._saved.append((InputPort, "Eval", orig_eval))
        InputPort.Eval = eval_

        orig_adv = Simulator.AdvanceTo

        def advance(sim, t_end):  # time only the simulation loop, not the build or metrics
            t.active = True
            try:
                return orig_adv(sim, t_end)
            finally:
                t.active = False

        self._saved.append((Simulator, "AdvanceTo", orig_adv))
        Simulator.AdvanceTo = advance

        orig_mon = Simulator.set_monitor

        def set_monitor(sim, monitor):
            return orig_mon(sim, t.wrap(("runner monitor", "monitor"), monitor))

        self._saved.append((Simulator, "set_monitor", orig_mon))
        Simulator.set_monitor = set_monitor
        return self

    def __exit__(self, *exc):
        for cls, name, orig in reversed(self._saved):
            setattr(cls, name, orig)
        return False


def _run(name: str, duration: float, tmp: Path, timers: Timers | None):
    s = load_scenario(name, [f"simulation.duration={duration}"])
    if timers is None:
        with CpuClock() as clock:
            m = run_scenario(s, tmp / name)
        m["simulate_cpu_time_s"] = clock.cpu
        return s, m
    with Instrument(timers):  # active inside Simulator.AdvanceTo only
        m = run_scenario(s, tmp / name)
    return s, m


def measure(name: str, duration: float, repeat: int = 1) -> dict:
    """Plain and instrumented runs of one scenario; a dict of per-step figures (seconds)."""
    best_plain, best_inst = None, None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for _ in range(repeat):
            s, m = _run(name, duration, tmp, None)
            if best_plain is None or m["simulate_wall_time_s"] < best_plain["simulate_wall_time_s"]:
                best_plain = m
            timers = Timers()
            _, mi = _run(name, duration, tmp, timers)
            if best_inst is None or mi["simulate_wall_time_s"] < best_inst[0]["simulate_wall_time_s"]:
                best_inst = (mi, timers)
    mi, timers = best_inst
    h = s.plant_config.time_step
    steps = round(best_plain["sim_time_s"] / h)
    by_sys = defaultdict(float)
    for (sysname, label), v in timers.self_time.items():
        by_sys[f"Eval <- {sysname}" if label == "Eval" else sysname] += v
    calls = sum(timers.calls.values())
    ovh = calls * _overhead_per_call(timers)
    py_inst = sum(by_sys.values())
    wall_inst = mi["simulate_wall_time_s"]
    # Drake: the instrumented wall outside every Python callback.  The wrappers' own call cost
    # that falls outside the timed intervals is counted here, so this errs on the high side and
    # the bound below on the low side.  Python of the plain run: the rest of its wall.
    drake = max(wall_inst - py_inst, 0.0)
    wall = best_plain["simulate_wall_time_s"]
    py_plain = max(wall - drake, 0.0)
    # The other extreme: all instrumentation cost beyond the no-op estimate charged to Python.
    drake_lo = wall - (py_inst - ovh)
    return dict(name=name, h=h, steps=steps, sim=best_plain["sim_time_s"], wall=wall,
                rtf=best_plain["realtime_factor"], rtf_cpu=best_plain["sim_time_s"] / best_plain["simulate_cpu_time_s"],
                wall_inst=wall_inst, drake=drake, python=py_plain,
                by_sys=dict(by_sys), overhead=ovh, calls=dict(timers.calls), times=dict(timers.self_time),
                status=best_plain["status"], build_inst=mi.get("build_time_s", float("nan")),
                bound=best_plain["sim_time_s"] / max(drake, 1e-12),
                bound_hi=best_plain["sim_time_s"] / drake_lo if drake_lo > 0 else float("inf"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="scenarios (default: the capsule scenarios)")
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds per scenario")
    ap.add_argument("--repeat", type=int, default=1, help="runs per scenario (fastest kept)")
    ap.add_argument("--calls", action="store_true", help="also print every callback's calls and time per step")
    args = ap.parse_args(argv)
    names = args.names or [n for n in capsule_scenarios() if n in bundled_scenarios()]
    rows = [measure(n, args.duration, args.repeat) for n in names]
    us = 1e6
    print(f"{'scenario':30s} {'step':>5s} {'wall/step':>9s} {'Drake':>7s} {'Python':>7s} {'py %':>5s} "
          f"{'RTF':>6s} {'RTFcpu':>6s} {'bound':>13s}  status")
    print(f"{'':30s} {'ms':>5s} {'us':>9s} {'us':>7s} {'us':>7s} {'':>5s} {'':>6s} {'':>6s} {'':>13s}")
    for r in rows:
        n = r["steps"]
        py_plain_share = r["python"] / r["wall"]
        print(f"{r['name']:30s} {1e3 * r['h']:5.1f} {us * r['wall'] / n:9.0f} {us * r['drake'] / n:7.0f} "
              f"{us * r['python'] / n:7.0f} {100 * py_plain_share:5.0f} {r['rtf']:6.2f} {r['rtf_cpu']:6.2f} "
              f"{r['bound']:6.2f}-{r['bound_hi']:<6.3g}  "
              f"{r['status']}")
    systems = sorted({k for r in rows for k in r["by_sys"]},
                     key=lambda k: -sum(r["by_sys"].get(k, 0.0) / r["steps"] for r in rows))
    print("\nPython self time per plant step (us), instrumented run; Drake = instrumented wall - Python:")
    short = [r["name"][:14] for r in rows]
    print(f"{'system':26s} " + " ".join(f"{s:>14s}" for s in short))
    for k in systems:
        print(f"{k:26s} " + " ".join(f"{us * r['by_sys'].get(k, 0.0) / r['steps']:14.1f}" for r in rows))
    print(f"{'timer overhead':26s} " + " ".join(f"{us * r['overhead'] / r['steps']:14.1f}" for r in rows))
    print(f"{'Drake (C++)':26s} " + " ".join(f"{us * r['drake'] / r['steps']:14.1f}" for r in rows))
    print(f"{'instrumented wall':26s} " + " ".join(f"{us * r['wall_inst'] / r['steps']:14.1f}" for r in rows))
    if args.calls:
        print("\nCallbacks: calls and exclusive time (us) per plant step:")
        for r in rows:
            print(f"  {r['name']}:")
            for key, c in sorted(r["calls"].items(), key=lambda kv: -r["times"][kv[0]]):
                print(f"    {key[0]:28s} {key[1]:34s} {c / r['steps']:7.3f} {us * r['times'][key] / r['steps']:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
