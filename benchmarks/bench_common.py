"""What the scenario benchmarks share: the scenario lists and a CPU clock around the simulation loop.

Imported by ``scenarios.py`` and ``step_breakdown.py`` (run from ``benchmarks/`` or as
``python benchmarks/<script>.py``); ``scenarios.py`` also uses ``step_breakdown.measure``.
"""
from __future__ import annotations

import time

from pydrake.systems.analysis import Simulator

CAPSULE_SCENARIOS = ["demo_capsule_helmholtz", "validation2_capsule_hm_coils", "capsule_em_hover",
                     "case3_single_arm", "case3_dual_arm", "case3_dual_arm_two_capsules", "case3_dual_arm_tracking"]
ROD_SCENARIOS = ["validation1_phantom", "case1_bronchoscopy_basic", "case1_bronchoscopy_design1",
                 "case1_bronchoscopy_design2"]

# Issue 16: RTFcpu goals (simulated time / CPU time of the loop) on the 2-core CI machine, idle.
RTF_GOALS = {
    "demo_capsule_helmholtz": 8.0, "validation2_capsule_hm_coils": 8.0, "capsule_em_hover": 8.0,
    "case3_single_arm": 2.5, "case3_dual_arm": 2.5, "case3_dual_arm_two_capsules": 2.5,
    "case3_dual_arm_tracking": 2.5,
    "case1_bronchoscopy_basic": 3.0, "case1_bronchoscopy_design1": 3.0, "case1_bronchoscopy_design2": 3.0,
    "validation1_phantom": 3.0,
    "case2_aortic_six_coils": 1.5,
}
DEFAULT_GOAL = 1.0  # every other bundled scenario: at least real time


class CpuClock:
    """Context manager: process CPU seconds spent inside Simulator.AdvanceTo (``.cpu``)."""

    def __enter__(self):
        self.cpu = 0.0
        self._orig = orig = Simulator.AdvanceTo

        def advance(sim, t_end):
            c0 = time.process_time()
            try:
                return orig(sim, t_end)
            finally:
                self.cpu += time.process_time() - c0

        Simulator.AdvanceTo = advance
        return self

    def __exit__(self, *exc):
        Simulator.AdvanceTo = self._orig
        return False
