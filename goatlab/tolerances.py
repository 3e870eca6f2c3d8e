"""Named tolerances: the small numbers the library divides by and compares with, in one place (as
trimesh's ``constants.tol``). Import the module (``from goatlab import tolerances as tol``) and say
``tol.ZERO``, so a reader sees at the call which kind of small a number is.

Lengths are metres, angles radians. The values are the ones the code always used, so no fit changes.
Tolerances of one measurement or one file format (a pick's reach, a weight sum's slack) stay beside
the code they belong to, named there.
"""

ZERO = 1e-12
"""A float this close to zero is zero: the floor of a divisor (a norm before normalising, a squared
length, a weight sum, an eigenvalue ratio)."""

DEGENERATE = 1e-9
"""A length (or a unit-free ratio) this small makes a direction degenerate: too short to normalise
reliably, a rank test of a singular value, a damping floor."""

UNIT = 1e-6
"""Unit-scale checks: a direction shorter than this has no direction to speak of; a rotation matrix is
orthonormal to this; a joint nearer than this to its rest place has not moved; intrinsics that agree
to this are the same camera's."""

ANGLE = 1e-8
"""An axis-angle shorter than this (radians) is no turn: the guard of Rodrigues' formula (smplx's)."""

LSQ_FTOL = 1e-6
"""The bundle adjustment's relative change of the cost that ends it (``scipy.optimize.least_squares``)."""

LSQ_XTOL = 1e-8
"""The bundle adjustment's relative change of the parameters that ends it."""

UNDISTORT_EPS = 1e-10
"""OpenCV's iterative undistortion stops when a step moves a point less than this (normalised image
coordinates)."""
