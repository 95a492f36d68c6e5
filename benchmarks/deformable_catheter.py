"""Probe (issue 18): can Drake couple a catheter (rigid-link rod) to a FEM vessel segment at a usable speed?

    python benchmarks/deformable_catheter.py [--duration S]

A straight FEM vessel (inner radius 2.5 mm, wall 1 mm, 60 mm long along x, E 0.1 MPa, nu 0.3,
held at both ends by wall boundary conditions) and a catheter (OD 1.5 mm, E 120 MPa, 100 mm,
20 elements, Drake SAP, 2 ms step), its tip 20 mm inside, inserted along the axis at 20 mm/s, sagging onto the
vessel's floor under gravity.  Printed side by side: the rod alone (no vessel), the rod in the FEM
vessel at three element counts; ms per step, RTFcpu (simulated / process CPU time in AdvanceTo),
the deformable contacts at the end and the vessel's largest displacement.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def tube_mesh(r_in, r_out, length, n_theta, n_x, n_r):
    """Tets of a cylindrical tube along x (structured in theta, x, r; the theta seam merged)."""
    from magdrake.models.fem_mesh import orient_tets, structured_tets

    th = np.linspace(0.0, 2 * np.pi, n_theta + 1)
    x = np.linspace(0.0, length, n_x + 1)
    r = np.linspace(r_in, r_out, n_r + 1)
    T, X, R = np.meshgrid(th, x, r, indexing="ij")
    nodes = np.stack([X, R * np.cos(T), R * np.sin(T)], axis=-1)
    v, t = structured_tets(nodes)
    idx = np.arange(len(v)).reshape(n_theta + 1, n_x + 1, n_r + 1)
    remap = np.arange(len(v))
    remap[idx[-1].ravel()] = idx[0].ravel()             # theta = 2 pi is theta = 0
    t = remap[t]
    used = np.unique(t)
    new = np.full(len(v), -1)
    new[used] = np.arange(len(used))
    return v[used], orient_tets(v[used], new[t])


def run(cells, duration, vessel=True):
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from magdrake.models.rod import RodParameters
    from magdrake.plant.continuum_robot import add_continuum_robot, desired_state
    from magdrake.plant.deformable_tissue import (DeformableTissueParams, add_deformable_tissue,
                                                  set_rigid_contact_for_deformable, tissue_displacements)

    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap"), b)
    L = 0.06
    tissue = None
    if vessel:
        v, t = tube_mesh(2.5e-3, 3.5e-3, L, *cells)
        tissue = add_deformable_tissue(plant, v, t, DeformableTissueParams(youngs_modulus=1e5, poisson_ratio=0.3),
                                       name="vessel", friction=0.1,
                                       walls=[((1e-6, 0, 0), (1, 0, 0)), ((L - 1e-6, 0, 0), (-1, 0, 0))])
    rod = RodParameters(length=0.1, outer_diameter=1.5e-3, inner_diameter=1.0e-3, youngs_modulus=120e6,
                        density=1100.0, n_segments=20)
    h = add_continuum_robot(plant, rod, name="catheter", X_WEntry=RigidTransform([-0.08, 0.0, 0.0]),
                            scene_graph=sg)
    if vessel:
        set_rigid_contact_for_deformable(plant, sg, list(h.collision_geometries), friction=0.1,
                                         resolution_hint=0.75e-3, modulus=1e7)
    plant.Finalize()
    x0 = desired_state(plant, h, insertion_position=0.0, insertion_velocity=0.02)
    x1 = desired_state(plant, h, insertion_position=0.02 * duration, insertion_velocity=0.02)
    traj = PiecewisePolynomial.FirstOrderHold([0.0, duration], np.column_stack([x0, x1]))
    src = b.AddSystem(TrajectorySource(traj))
    b.Connect(src.get_output_port(), plant.get_desired_state_input_port(h.model_instance))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    sim.Initialize()
    c0 = time.process_time()
    sim.AdvanceTo(duration)
    cpu = time.process_time() - c0
    steps = duration / 0.002
    n_df, u = 0, 0.0
    if vessel:
        n_df = plant.get_contact_results_output_port().Eval(pc).num_deformable_contacts()
        u = float(np.linalg.norm(tissue_displacements(plant, pc, tissue), axis=1).max())
    tip = plant.EvalBodyPoseInWorld(pc, h.bodies[-1]).translation()
    return dict(tets=tissue.num_elements if vessel else 0, ms=1e3 * cpu / steps, rtf=duration / cpu,
                contacts=n_df, u=u, tip=tip)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=0.5)
    a = ap.parse_args(argv)
    model = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    print(f"machine: {model}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"catheter 100 mm, 20 elements, inserted at 20 mm/s for {a.duration} s; vessel r 2.5-3.5 mm x 60 mm")
    print(f"{'case':>28} {'tets':>6} {'ms/step':>8} {'RTFcpu':>7} {'contacts':>8} {'max u um':>8} {'tip x mm':>8}")
    for label, cells, vessel in [("rod alone", None, False), ("rod in FEM vessel", (12, 12, 1), True),
                                 ("rod in FEM vessel", (16, 24, 2), True), ("rod in FEM vessel", (24, 40, 2), True)]:
        r = run(cells, a.duration, vessel)
        print(f"{label:>28} {r['tets']:6d} {r['ms']:8.2f} {r['rtf']:7.3f} {r['contacts']:8d} {1e6 * r['u']:8.1f} "
              f"{1e3 * r['tip'][0]:8.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
