"""Plug-ins: your own LeafSystem in place of a built-in part, named in the scenario file.

::

    controller: !PythonSystem {factory: "mypkg.control:make", params: {kp: [8, 8, 8]}}

``factory`` is ``"package.module:function"`` (imported) or ``"path/to/file.py:function"``
(loaded from that file, relative to the current folder); it is called as
``factory(station, scenario, **params)`` with the :class:`~magdrake.builders.station.Station`
record (plant, robots, magnets, sources) and the scenario, and returns a LeafSystem.

Ports are matched by name.  An input port named like one of the station's exported outputs
(``body_poses``, ``robot_poses``, ``magnet_field``, ``<array>.readings``, ``<coil>.applied_currents``,
...) or like a signal the part is given (``poses``, ``desired_<robot>``, ``targets``) is
connected to it, after a size check; an output port named like one of the station's exported
inputs (``<coil>.currents``, ``<arm>.desired_state``, ``<rod>.desired_state``) drives it.  The
contract of each part:

=================  ========================================================  ==============================
part               inputs it may have (besides station outputs)               outputs
=================  ========================================================  ==============================
trajectory         (none)                                                     ``desired`` (9: p m, v m/s, unit heading)
estimator          (none)                                                     ``poses`` (6: p m, unit direction);
                                                                              optional ``nis`` (2)
controller         ``poses`` (6 per controlled robot), ``desired_<robot>`` (9)  ``targets`` (6 per controlled
                                                                              robot) for the allocation, and/or
                                                                              station inputs
allocation         ``targets``, ``poses``                                     station inputs
=================  ========================================================  ==============================

Controlled robots are the capsules with a trajectory, in the order of ``robots``.  A controller
with ``targets`` and no plug-in allocation gets the built-in one (arm-held magnets or coils), set
up from the controller system's ``allocation_settings`` attribute if it has one: a dict of
``ControllerConfig`` fields (``orientation``: ``"open_loop"``, the default, when the first three
target rows are a unit heading, ``"pid"`` when they are a torque in N*m; ``field_magnitude``,
``max_force``, ``heading_target``, ``damping``, ...).  Errors are
``BuildError`` naming the part's path (``controller``) and the port, so ``magdrake check`` reports
them with exit code 2.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from pydrake.systems.framework import LeafSystem, PortDataType

from .. import scenario as sc
from ..scenario_io import ScenarioError
from ..scenario_io.schema import plugin_params
from .errors import BuildError

__all__ = ["load_factory", "make_plugin", "add_given_system", "connect_plugin_inputs", "plugin_output", "drive_station_inputs"]


def load_factory(spec: str, path: str):
    """The function named by ``spec`` ('package.module:function' or 'file.py:function')."""
    mod_name, _, fn_name = spec.rpartition(":")
    try:
        if mod_name.endswith(".py"):
            file = Path(mod_name)
            if not file.is_file():
                raise BuildError(f"{path}.factory: file '{mod_name}' not found (relative to {Path.cwd()})")
            unique = f"magdrake_plugin_{abs(hash(str(file.resolve())))}"
            module = sys.modules.get(unique)
            if module is None:
                module_spec = importlib.util.spec_from_file_location(unique, file)
                module = importlib.util.module_from_spec(module_spec)
                sys.modules[unique] = module
                module_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(mod_name)
    except BuildError:
        raise
    except Exception as exc:  # an import error or an error in the module itself
        raise BuildError(f"{path}.factory: cannot import '{mod_name}': {type(exc).__name__}: {exc}") from None
    fn = getattr(module, fn_name, None)
    if not callable(fn):
        raise BuildError(f"{path}.factory: '{mod_name}' has no function '{fn_name}'")
    return fn


def make_plugin(builder, station, scenario, part: sc.PythonSystem, path: str, name: str):
    """Call the factory of ``part`` and add its system to ``builder`` under ``name``."""
    fn = load_factory(part.factory, path)
    try:
        params = plugin_params(part)
    except ScenarioError as exc:
        raise BuildError(f"{path}.{exc}") from None
    try:
        system = fn(station, scenario, **params)
    except BuildError:
        raise
    except Exception as exc:
        raise BuildError(f"{path}: {part.factory}(station, scenario, **params) raised "
                         f"{type(exc).__name__}: {exc}") from None
    if not isinstance(system, LeafSystem):
        raise BuildError(f"{path}: {part.factory} returned {type(system).__name__}, expected a LeafSystem")
    system.set_name(name)
    return builder.AddSystem(system)


def add_given_system(builder, system, kind, path: str, name: str):
    """Add a system given in Python (in place of a built-in part) under ``name``, unless named."""
    from pydrake.systems.framework import System

    if not isinstance(system, System):
        raise BuildError(f"{path}: expected a Drake system, got {type(system).__name__}")
    if not system.get_name():
        system.set_name(name)
    return builder.AddSystem(system)


def _size(port):
    return port.size() if port.get_data_type() == PortDataType.kVectorValued else None


def connect_plugin_inputs(builder, station, system, path: str, signals: dict) -> None:
    """Connect every input port of ``system``: from ``signals`` (name -> output port) or the
    station's output of that name; BuildError for a port that matches nothing or has the wrong size."""
    for k in range(system.num_input_ports()):
        port = system.get_input_port(k)
        name = port.get_name()
        if name in signals:
            src = signals[name]
        elif station.diagram.HasOutputPort(name):
            src = station.output_port(name)
        else:
            available = sorted(signals) + [station.diagram.get_output_port(j).get_name()
                                           for j in range(station.diagram.num_output_ports())]
            raise BuildError(f"{path}: input port '{name}' matches no signal; available: {', '.join(available)}")
        if _size(port) != _size(src):
            what = lambda n: "abstract" if n is None else f"size {n}"  # noqa: E731
            raise BuildError(f"{path}: input port '{name}' has {what(_size(port))}, the signal has {what(_size(src))}")
        try:
            builder.Connect(src, port)
        except RuntimeError as exc:
            raise BuildError(f"{path}: input port '{name}': {' '.join(str(exc).split())}") from None


def plugin_output(system, name: str, size: int | None, path: str, required: bool = True):
    """The output port ``name`` of a plug-in (with ``size`` when given), or None when optional."""
    if not system.HasOutputPort(name):
        if not required:
            return None
        outs = [system.get_output_port(k).get_name() for k in range(system.num_output_ports())]
        raise BuildError(f"{path}: the system has no output port '{name}' (it has {outs or 'none'})")
    port = system.GetOutputPort(name)
    if size is not None and _size(port) != size:
        raise BuildError(f"{path}: output port '{name}' has size {_size(port)}, expected {size}")
    return port


def drive_station_inputs(station, system, path: str) -> dict:
    """The outputs of ``system`` named like the station's exported inputs (size-checked):
    station input name -> output port.  The caller connects them (once every driver is known)."""
    out = {}
    for k in range(system.num_output_ports()):
        port = system.get_output_port(k)
        name = port.get_name()
        if station.diagram.HasInputPort(name):
            want = station.input_port(name).size()
            if _size(port) != want:
                raise BuildError(f"{path}: output port '{name}' has size {_size(port)}, the station input expects {want}")
            out[name] = port
    return out
