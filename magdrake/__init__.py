"""magdrake: magnetically navigated medical robots on Drake.

The public API (names load on first use, so ``import magdrake`` is instant)::

    from magdrake import load_scenario, build_station, add_trajectories, add_capsule_controller

Scenarios (:mod:`magdrake.scenario`, :mod:`magdrake.scenario_io`)
    ``load_scenario``, ``parse_scenario_text``, ``scenario_to_yaml``, ``Scenario``,
    ``PythonSystem`` (a plug-in), ``ScenarioError``.
The station and its closed loop (:mod:`magdrake.builders`)
    ``make_station`` (a Diagram with exported ports, after ``MakeHardwareStation``),
    ``build_station`` (the same with its handles, a ``Station``), ``add_trajectories``,
    ``add_estimator``, ``add_capsule_controller``, ``add_rod_control``,
    ``add_open_loop_commands``, ``add_arm_holds``, ``add_contact_monitor``, ``add_logging``,
    ``build_simulation``, ``set_initial_conditions``, ``check_build``, ``BuildError``.
Running (:mod:`magdrake.runner`)
    ``run_scenario`` (a results folder: scenario.yaml, timeseries.csv, metrics.json).
Systems (:mod:`magdrake.systems`), for diagrams of your own
    ``MagneticWrench``, ``RobotMagnet``, ``SourceBinding``, ``MagneticSensorArray``,
    ``CapsulePositionController``, ``DesiredPoseSource``, ``CsvLogger``, ``gather_events``.

None of these names is also a Drake name or a scenario config class.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "load_scenario": "magdrake.scenario_io",
    "parse_scenario_text": "magdrake.scenario_io",
    "scenario_to_yaml": "magdrake.scenario_io",
    "ScenarioError": "magdrake.scenario_io",
    "Scenario": "magdrake.scenario",
    "PythonSystem": "magdrake.scenario",
    "Station": "magdrake.builders",
    "make_station": "magdrake.builders",
    "build_station": "magdrake.builders",
    "add_trajectories": "magdrake.builders",
    "add_estimator": "magdrake.builders",
    "add_capsule_controller": "magdrake.builders",
    "add_rod_control": "magdrake.builders",
    "add_open_loop_commands": "magdrake.builders",
    "add_arm_holds": "magdrake.builders",
    "add_contact_monitor": "magdrake.builders",
    "add_logging": "magdrake.builders",
    "build_simulation": "magdrake.builders",
    "set_initial_conditions": "magdrake.builders",
    "check_build": "magdrake.builders",
    "BuildError": "magdrake.builders",
    "run_scenario": "magdrake.runner",
    "MagneticWrench": "magdrake.systems.magnetic_wrench",
    "RobotMagnet": "magdrake.systems.magnetic_wrench",
    "SourceBinding": "magdrake.systems.magnetic_wrench",
    "MagneticSensorArray": "magdrake.systems.sensor_array",
    "CapsulePositionController": "magdrake.systems.capsule_controller",
    "DesiredPoseSource": "magdrake.systems.trajectory_source",
    "CsvLogger": "magdrake.systems.csv_logger",
    "gather_events": "magdrake.systems.events",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'magdrake' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + __all__)
