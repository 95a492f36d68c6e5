"""Wiring an anatomy contact's force system into a diagram (after ``plant.Finalize()``).

:func:`magdrake.plant.anatomy_contact.add_anatomy_contact` registers the contact model with the
plant (the plant layer, which imports only models/); the ``"lumen_force"`` method also needs a
:class:`~magdrake.systems.lumen_contact.LumenContactForce` system in the diagram, which
:func:`connect_anatomy_contact` adds and wires.  For the other methods it does nothing.
"""
from __future__ import annotations

from ..plant.anatomy_contact import AnatomyContact
from ..systems.lumen_contact import LumenContactForce, stable_penalty

__all__ = ["connect_anatomy_contact"]


def connect_anatomy_contact(builder, contact: AnatomyContact, *, connect_to_plant: bool = True):
    """Add and wire the lumen force system of ``contact`` (method "lumen_force"); returns it (else None).

    Its inputs ``body_poses`` and ``body_spatial_velocities`` come from the plant; with
    ``connect_to_plant`` its ``spatial_forces`` output feeds the plant's ``applied_spatial_force``
    input; pass False to combine it with other wrenches yourself.  The system is also stored in
    ``contact.force_system`` (read by
    :func:`~magdrake.plant.anatomy_contact.robot_body_contact_forces`).
    """
    if contact.method != "lumen_force":
        return None
    plant, m = contact.plant, contact.material
    if not plant.is_finalized():
        raise ValueError("connect_anatomy_contact must be called after plant.Finalize()")
    m_pt = min(b.default_mass() for h in contact.robots for b in h.bodies) / m.samples_per_body
    k, c = stable_penalty(m_pt, plant.time_step(), stability=m.lumen_stability)
    k = k if m.lumen_stiffness is None else m.lumen_stiffness
    c = c if m.lumen_damping is None else m.lumen_damping
    sys_ = builder.AddSystem(LumenContactForce(
        plant, contact.geometry, contact.robots, stiffness=k, damping=c, friction=m.friction,
        samples_per_body=m.samples_per_body, slip_velocity=m.slip_velocity))
    sys_.set_name("lumen_contact_force")
    builder.Connect(plant.get_body_poses_output_port(), sys_.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(), sys_.GetInputPort("body_spatial_velocities"))
    if connect_to_plant:
        builder.Connect(sys_.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())
    contact.force_system = sys_
    return sys_
