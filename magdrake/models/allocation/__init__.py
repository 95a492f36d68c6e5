"""Inverse actuation: currents or arm joints for a desired field / force / torque (paper III.C).

Two allocators, both pure numpy/scipy and stateless between calls (warm start = current state,
or, for the coils, the previous call's active set passed back by the caller):

* :class:`ElectromagnetAllocator` -- stationary coils, linear in the currents (eqs. 9, 16-17, 34):
  ``y = A I``, ``A = M(m) B_bar``, solved as the bounded, weighted, optionally regularised least
  squares  ``min ||W (A I - y*)||^2 + lam ||I||^2  s.t. |I_j| <= I_max,j``  (BVLS as scipy's
  ``lsq_linear`` runs it, :mod:`.bvls`, with a KKT-checked warm start on the last active set).
  The reference used an unconstrained pseudo-inverse (eq. 34) and asked for ~50 kA per coil; here
  the currents respect their limits and saturation, rank and conditioning are reported.
* :class:`PermanentMagnetAllocator` -- permanent magnets carried by arms (eqs. 4-5, 25, 27-30, 33):
  the nonlinear map ``y(q)`` is linearised analytically, ``J = sum_k (dy/dxi_k) J_arm,k`` with the
  magnet pose twist ``xi_k = [dtheta; dp]``, and one damped least-squares step
  ``dq = (J^T W J + lam^2 I)^-1 J^T W (y* - y)`` is taken per control tick, with adaptive damping,
  a joint-increment (speed) limit and joint position limits (active set).

Row weights W = diag(w)^2 make the rows commensurate: heading rows are in radians (weight
``heading_weight`` per rad), field rows are divided by ``field_ref`` (T), torque rows by
``torque_ref`` (N m; default |m_r| field_ref) and force rows by ``force_ref`` (N; default
|m_r| gradient_ref). A weighted residual of 0.01 therefore means "1 % of the reference scale".

Target blocks (modes are block names joined by "_"): "field" b (T), "bhat" unit field direction
(open-loop heading, eq. 25; PM only), "torque" tau = m x b (eq. 14), "force" f = grad(m.b)
(eqs. 12-13). E.g. "field_force" = [b*; f*] (eq. 27 with a field magnitude), "torque" (eq. 34).

Modules: :mod:`.targets` (blocks, weights), :mod:`.electromagnets`, :mod:`.magnet_pose` (pose
derivatives of the dipole field), :mod:`.permanent_magnets`.
"""
from .electromagnets import CurrentAllocation, ElectromagnetAllocator
from .magnet_pose import dipole_field_hessian, magnet_pose_jacobian
from .permanent_magnets import ArmAllocation, PermanentMagnetAllocator
from .targets import FIELD_REF, GRADIENT_REF

__all__ = [
    "ElectromagnetAllocator",
    "CurrentAllocation",
    "PermanentMagnetAllocator",
    "ArmAllocation",
    "dipole_field_hessian",
    "magnet_pose_jacobian",
    "FIELD_REF",
    "GRADIENT_REF",
]
