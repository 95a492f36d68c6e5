"""Physical constants (SI)."""

#: Vacuum permeability mu0 in T*m/A (CODATA 2018: 1.25663706212e-6).
MU0 = 1.25663706212e-6

#: mu0 / (4 pi) in T*m/A.
MU0_4PI = MU0 / (4.0 * 3.141592653589793)

#: Tesla per gauss.
GAUSS = 1e-4
