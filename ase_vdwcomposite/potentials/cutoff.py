"""Truncation of a pair potential at a centre-distance cutoff r_c (pure math, numba kernels).

Three modes, the ones LAMMPS and ASE users know:

``"truncate"``
    U_c(r) = U(r) for r < r_c, 0 beyond (LAMMPS default; the paper's "maximum interaction
    distance").  Energy jumps by U(r_c) where a pair crosses r_c.
``"shift"``
    U_c(r) = U(r) − U(r_c) (LAMMPS ``pair_modify shift yes``).  Energy continuous, force and
    Hessian jump.
``"smooth"`` (default)
    U_c(r) = U(r) S(t), t = (r − r_on)/(r_c − r_on), with the quintic switch S of
    :func:`switch` on r_on = r_c − width.  Energy, force and Hessian are continuous everywhere,
    which Newton and trust-region minimisers need to converge cleanly.  The default width is
    10 % of r_c; the potential is unchanged below r_on.

All three reduce to one form: U_c = S(t) (U − e_shift) for r < r_c, with r_on = r_c (S ≡ 1) for
the first two modes.  The kernels take that form as a 3-vector ``c = (r_on, r_c, e_shift)``.
"""
import numpy as np

from .._jit import jit
from ..errors import plain


MODES = ("truncate", "shift", "smooth")
DEFAULT_MODE = "smooth"
#: Default switching width of the "smooth" mode, as a fraction of the cutoff.
DEFAULT_WIDTH_FRACTION = 0.1

C_RON, C_RC, C_SHIFT = range(3)


@jit(inline="always")
def switch(t):
    """Quintic switch S(t) = 1 − 10t³ + 15t⁴ − 6t⁵ and its derivatives (S, S', S'').

    S(0) = 1, S(1) = 0, S' and S'' vanish at both ends (C² switch).  t outside [0, 1] is
    clamped (branch-free), which gives exactly (1, 0, 0) and (0, 0, 0) there.
    """
    t = min(max(t, 0.0), 1.0)
    t2 = t * t
    omt = 1.0 - t
    s = 1.0 - t2 * t * (10.0 - 15.0 * t + 6.0 * t2)
    ds = -30.0 * t2 * omt * omt
    d2s = -60.0 * t * omt * (1.0 - 2.0 * t)
    return s, ds, d2s


@jit(inline="always")
def switched(r, u, g, d2u, r_on, width):
    """(U S, (U S)'/r, (U S)'') at distance r (Å) for the switch on [r_on, r_on + width]."""
    s, ds, d2s = switch((r - r_on) / width)
    ds /= width
    d2s /= width * width
    return u * s, g * s + u * ds / r, d2u * s + 2.0 * g * r * ds + u * d2s


@jit(inline="always")
def apply_cutoff(r2, r, u, g, d2u, c):
    """Truncated (U, U'/r, U'') from the raw values at squared distance ``r2`` (Å²).

    ``r`` is the distance (Å) or ≤ 0 to take sqrt(r2) where the switch needs it; ``c`` is the
    cutoff vector (r_on, r_c, e_shift).
    """
    if r2 >= c[C_RC] * c[C_RC]:
        return 0.0, 0.0, 0.0
    u = u - c[C_SHIFT]
    if r2 <= c[C_RON] * c[C_RON]:
        return u, g, d2u
    if r <= 0.0:
        r = np.sqrt(r2)
    return switched(r, u, g, d2u, c[C_RON], c[C_RC] - c[C_RON])


class Cutoff:
    """A centre-distance cutoff.

    Parameters
    ----------
    cutoff : float
        r_c, Å (paper: 8000 Å).
    mode : {"truncate", "shift", "smooth"}
        See the module docstring; default ``"smooth"``.
    width : float, optional
        Switching width of the ``"smooth"`` mode, Å (default 0.1·r_c).  Ignored otherwise.
    """

    def __init__(self, cutoff, mode=DEFAULT_MODE, width=None):
        if mode not in MODES:
            raise ValueError(f"unknown cutoff mode {mode!r}; expected one of {MODES}")
        if not (np.isfinite(cutoff) and cutoff > 0):
            raise ValueError(f"cutoff must be a positive finite distance in Å, got {plain(cutoff)}")
        if width is None:
            width = DEFAULT_WIDTH_FRACTION * cutoff
        if mode == "smooth" and not (0 < width <= cutoff):
            raise ValueError(f"switching width must be in (0, cutoff={cutoff}] Å, got "
                             f"{plain(width)}")
        self.cutoff = float(cutoff)
        self.mode = mode
        self.width = float(width) if mode == "smooth" else 0.0

    def vector(self, potential):
        """Kernel vector (r_on, r_c, e_shift) for ``potential`` (an object with ``energy(r)``)."""
        shift = float(potential.energy(self.cutoff)) if self.mode == "shift" else 0.0
        return np.array([self.cutoff - self.width, self.cutoff, shift])

    def __repr__(self):
        w = f", width={self.width!r}" if self.mode == "smooth" else ""
        return f"Cutoff({self.cutoff!r}, mode={self.mode!r}{w})"
