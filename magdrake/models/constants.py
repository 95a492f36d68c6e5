"""Physical constants (SI)."""

#: Vacuum permeability mu0 in T*m/A (CODATA 2022, as scipy.constants.mu_0 and magpylib).
MU0 = 1.25663706127e-6

#: mu0 / (4 pi) in T*m/A.
MU0_4PI = MU0 / (4.0 * 3.141592653589793)

#: Tesla per gauss.
GAUSS = 1e-4
