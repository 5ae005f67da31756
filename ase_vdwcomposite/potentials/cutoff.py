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


def force_error(potential, cut, r):
    """|F_c(r) − F(r)|, eV/Å: how much the truncation ``cut`` (a :class:`Cutoff`) changes the
    force of one pair at centre distance ``r`` (Å, array)."""
    r = np.asarray(r, dtype=float)
    du = potential.first_derivative(r)
    if cut.mode != "smooth":
        return np.where(r < cut.cutoff, 0.0, np.abs(du))
    u = potential.energy(r)
    t = np.clip((r - (cut.cutoff - cut.width)) / cut.width, 0.0, 1.0)
    s = 1.0 - t**3 * (10.0 - 15.0 * t + 6.0 * t * t)
    ds = -30.0 * t * t * (1.0 - t)**2 / cut.width
    return np.abs(du * s + u * ds - du)


def far_field_bound(potential, cut, density, dim):
    """Upper bound of the force error, eV/Å, that the truncation ``cut`` leaves on one particle
    in a scene of uniform particle number density ``density`` (Å⁻² in 2D, Å⁻³ in 3D): the
    pair force errors of :func:`force_error` summed without cancellation over the particles
    beyond the switch's start, ∫ |ΔF(r)| ρ ω_d r^(d−1) dr (ω₂ = 2π, ω₃ = 4π).  The true error
    is smaller: the far field of a homogeneous scene pulls from every side."""
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {plain(dim)}")
    start = cut.cutoff - cut.width
    # geometric grid to 64 r_c (the tail beyond it, ~r⁻⁷, is added analytically below)
    r = np.geomspace(start, 64.0 * cut.cutoff, 4097)
    shell = (2.0 * np.pi * r) if dim == 2 else (4.0 * np.pi * r * r)
    f = force_error(potential, cut, r) * shell
    total = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r)))
    # beyond the grid |U'| ~ 6|U|/r ∝ r⁻⁷: ∫ c r^(d−8) dr = c r^(d−7) / (7 − d)
    end = r[-1]
    total += f[-1] * end / (7.0 - dim)
    return density * total


def auto_cutoff(potential, density, dim, tol, mode=DEFAULT_MODE, resolution=10.0):
    """The smallest cutoff, Å, a multiple of ``resolution`` (Å, default 1 nm), whose
    :func:`far_field_bound` at ``density`` in ``dim`` dimensions is at most ``tol`` eV/Å, for
    the truncation ``mode`` with its default switching width.  At least the contact distance
    2R plus the Everaers well (4R)."""
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"far_field_tol must be a positive force in eV/Å, got {plain(tol)}")
    if not (np.isfinite(density) and density > 0):
        raise ValueError(f"the particle density must be positive, got {plain(density)}")
    lo = 2.0 * potential.contact  # (the near field, where the potential is anything but a tail)

    def ok(rc):
        return far_field_bound(potential, Cutoff(rc, mode), density, dim) <= tol
    hi = 2.0 * lo
    while not ok(hi):
        hi *= 2.0
        if hi > 1e4 * lo:
            raise ValueError(f"no cutoff below {plain(hi)} Å meets far_field_tol = "
                             f"{plain(tol)} eV/Å")
    lo_k, hi_k = int(np.floor(lo / resolution)), int(np.ceil(hi / resolution))
    if ok(lo_k * resolution):
        return lo_k * resolution
    while hi_k - lo_k > 1:  # ok(hi_k), not ok(lo_k)
        mid = (lo_k + hi_k) // 2
        lo_k, hi_k = (lo_k, mid) if ok(mid * resolution) else (mid, hi_k)
    return float(hi_k * resolution)
