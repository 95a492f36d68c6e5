"""The run's time series on top of a station: ``add_contact_monitor`` and ``add_logging``.

``add_logging`` adds a ``CsvLogger`` (``timeseries.csv``, streamed and flushed row by row) whose
columns carry their SI unit: the capsules' state and desired pose (``CapsuleStateSignals``), the
field, force and torque at every magnet, the applied coil currents, the arms' joints, the rods'
signals, the estimate and its consistency, the allocation diagnostics and the contact summary.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..systems.csv_logger import CsvLogger
from ..systems.signals import CapsuleStateSignals
from .station import Station

__all__ = ["add_contact_monitor", "add_logging"]


def add_contact_monitor(builder, station: Station):
    """A ``ContactMonitor`` of every robot against the anatomy (None without an anatomy): its
    ``contact`` output (forces, penetration, collisions) is logged and scored."""
    if station.env_setup is None:
        return None
    from ..systems.contact_monitor import ContactMonitor, MonitoredRobot

    plant = station.plant
    mon = []
    for n, h in station.robots.items():
        g = list(plant.GetCollisionGeometriesForBody(h.body))
        mon.append(MonitoredRobot(n, g))  # a capsule is one body: no tip columns
    if station.rods is not None:
        for n, h in station.rods.handles.items():
            tip = list(plant.GetCollisionGeometriesForBody(h.bodies[-1]))
            mon.append(MonitoredRobot(n, h.collision_geometries, tip))
    sys_ = builder.AddSystem(ContactMonitor(mon, station.env_setup.geometry_ids, station.scenario.plant_config.time_step))
    sys_.set_name("contact_monitor")
    builder.Connect(station.output_port("contact_results"), sys_.GetInputPort("contact_results"))
    if getattr(station.env_setup, "tissue", None) is not None:  # FEM tissue: displacement and strain
        from ..systems.tissue_monitor import TissueMonitor

        s = station.scenario
        tm = builder.AddSystem(TissueMonitor(station.env_setup.tissue, 1.0 / s.simulation.log_rate,
                                             normal=station.env_setup.contact.normal))
        tm.set_name("tissue_monitor")
        builder.Connect(station.output_port("deformable_body_configuration"), tm.GetInputPort("configuration"))
        station.env_setup.tissue_monitor = tm
    return sys_


def add_logging(builder, station: Station, *, out_dir, desired_ports: dict, tracking=None, loop=None,
                rod_wiring=None, contact_monitor=None):
    """The ``CsvLogger`` (name ``csv_logger``) writing ``out_dir/timeseries.csv`` (``os.devnull``
    when ``out_dir`` is None).  Returns ``(logger, signals)``: the logger and the
    ``CapsuleStateSignals`` system."""
    s = station.scenario
    caps = list(station.robots.values())
    signals = builder.AddSystem(CapsuleStateSignals(caps, with_desired=list(desired_ports),
                                                    log_period=1.0 / s.simulation.log_rate))
    builder.Connect(station.output_port("body_poses"), signals.GetInputPort("body_poses"))
    builder.Connect(station.output_port("body_spatial_velocities"), signals.GetInputPort("body_velocities"))
    for n, port in desired_ports.items():
        builder.Connect(port, signals.GetInputPort(f"desired_{n}"))
    groups = [("robot_state", signals.columns)]
    mnames = [m.name for m in station.magnets]
    groups.append(("magnet_field", [f"{n}.field_{c}_T" for n in mnames for c in "xyz"]))
    groups.append(("magnet_force", [f"{n}.force_{c}_N" for n in mnames for c in "xyz"]))
    groups.append(("magnet_torque", [f"{n}.torque_{c}_Nm" for n in mnames for c in "xyz"]))
    extra = []
    if rod_wiring is not None:
        extra += list(rod_wiring.log_groups)
    if tracking is not None:
        n, est = tracking["robot"], tracking["estimator"]
        extra.append((f"estimate_{n}", [f"{n}.estimated_{c}_m" for c in "xyz"]
                      + [f"{n}.estimated_heading_{c}" for c in "xyz"], est.GetOutputPort("poses")))
        if est.HasOutputPort("nis"):
            extra.append((f"nis_{n}", [f"{n}.nis", f"{n}.nis_dof"], est.GetOutputPort("nis")))
        if tracking.get("array_name"):
            extra.append((f"sampled_{n}", [f"{n}.sampled_{c}_m" for c in "xyz"]
                          + [f"{n}.sampled_heading_{c}" for c in "xyz"],
                          station.output_port(f"{tracking['array_name']}.sampled_pose")))
    for name, src in station.current_sources.items():
        extra.append((f"cmd_{name}", [f"{name}.{n}_A" for n in src.input_names],
                      station.output_port(f"{name}.applied_currents")))
    for n in station.arms:
        extra.append((f"arm_{n}", [f"{n}.q{j + 1}_rad" for j in range(6)] + [f"{n}.magnet_{c}_m" for c in "xyz"], None))
    if loop is not None and loop.current_allocation is not None:
        aname, alloc_sys = loop.current_allocation
        extra.append(("current_allocation", [f"{aname}.allocation_rank", f"{aname}.condition_number",
                                             f"{aname}.relative_residual", f"{aname}.saturated_coils"],
                      alloc_sys.GetOutputPort("diagnostics")))
    if loop is not None and loop.allocation is not None and station.arms:
        cols = [f"{n}.manipulability" for n in station.arms]
        ctrl_names = loop.controlled
        cols += [f"{n}.heading_error_deg" for n in ctrl_names] + [f"{n}.force_error_N" for n in ctrl_names]
        cols += [f"{n}.field_magnitude_T" for n in ctrl_names]
        extra.append(("allocation", cols, loop.allocation.GetOutputPort("diagnostics")))
    if contact_monitor is not None:
        extra.append(("contact", contact_monitor.columns, contact_monitor.GetOutputPort("contact")))
    tissue = getattr(station.env_setup, "tissue_monitor", None)  # environment.model: deformable
    if tissue is not None:
        extra.append(("tissue", tissue.columns, tissue.GetOutputPort("tissue")))
    logger = builder.AddSystem(CsvLogger(os.devnull if out_dir is None else Path(out_dir) / "timeseries.csv",
                                         groups + [(g, cols) for g, cols, _ in extra], s.simulation.log_rate))
    logger.set_name("csv_logger")
    builder.Connect(signals.GetOutputPort("signals"), logger.GetInputPort("robot_state"))
    for g in ("magnet_field", "magnet_force", "magnet_torque"):
        builder.Connect(station.output_port(g), logger.GetInputPort(g))
    arm_sig = None
    if station.arms:
        from ..systems.signals import ArmSignals

        arm_sig = builder.AddSystem(ArmSignals(station.plant, list(station.arms.values())))
        builder.Connect(station.output_port("body_poses"), arm_sig.GetInputPort("body_poses"))
        for n in station.arms:
            builder.Connect(station.output_port(f"{n}.state"), arm_sig.GetInputPort(f"{n}_state"))
    for g, cols, port in extra:
        if port is None:
            port = arm_sig.GetOutputPort(g.replace("arm_", "", 1))
        builder.Connect(port, logger.GetInputPort(g))
    return logger, signals
