"""Everaers–Ejtehadi colloid potential between two spheres (pure math, numba kernels).

U(r) = U_R(r) + U_A(r) for centre distance r between spheres of radius R (equal radii):

    U_A = -A/6 [2R²/(r² − 4R²) + 2R²/r² + ln((r² − 4R²)/r²)]
    U_R =  A σ⁶/(37800 r) [(r² − 14Rr + 54R²)/(r − 2R)⁷ + (r² + 14Rr + 54R²)/(r + 2R)⁷
                          − (2r² − 60R²)/r⁷]

(Everaers & Ejtehadi, PRE 67, 041710 (2003); LAMMPS ``pair_style colloid``, large–large).

The textbook transcription cancels catastrophically in the tail (the attractive bracket is
O(y) term by term but O(y³) in sum, y = 4R²/r²; the repulsive bracket is O(1/r⁵) term by term but
O(R⁶/r¹¹) in sum) and forms r² − 4R² with cancellation near contact.  Here:

* beyond r = 4R the attraction is evaluated from r² alone, in w = 2R²/(r² − 2R²) = y/(2 − y):
  U_A = −(A/3) w³ Σ_j (1 − 1/(2j + 3)) w²ʲ (all terms positive, 10 terms reach 2e-17),
  U_A'/r = (2A/3R²) w⁴/(1 − w²)², U_A'' = −(2A/3R²) w⁴ (7 + w)(1 + w)/(1 − w²)³;
* below 4R, r² − 4R² = (r − 2R)(r + 2R) is formed from the exact gap h = r − 2R, and
  U_A' = (A/6) y³/(r (1 − y)²), U_A'' = −(A/6) y³ (7 − 3y)/(r² (1 − y)³) are cancellation-free;
* the repulsive bracket is rewritten in powers of h, r + 2R and r (partial fractions), and beyond
  r = 10R summed as its series U_R = A σ⁶/(37800 r⁶) Σ_{k≥6, even} c_k (R/r)ᵏ;
* beyond ``r_rep`` (computed per parameter set) the repulsion is below 2⁻⁵⁶ of the attraction
  in value, first and second derivative and is not evaluated at all.

Centre distances r ≤ 2R (overlap) give U = +inf, dU/dr = −inf, d²U/dr² = +inf.
"""
import functools
from math import comb, inf, log, sqrt

import numpy as np

from .._jit import jit
from ..errors import plain

# Attraction beyond 4R: U_A = -(A/3) w³ Σ_j W_COEF[j] w²ʲ, W_COEF[j] = 1 − 1/(2j + 3);
# w² ≤ 1/49 there, so 10 terms leave < 2e-17 relative.  Evaluated by Estrin's scheme (short
# dependency chain) in _w_series.
W_COEF = np.array([1.0 - 1.0 / (2 * j + 3) for j in range(10)])
_W0, _W1, _W2, _W3, _W4, _W5, _W6, _W7, _W8, _W9 = (float(c) for c in W_COEF)


def _rep_series_coefficient(k):
    """c_k of r⁵·(repulsive bracket) = Σ c_k xᵏ, x = R/r (exact integer)."""
    v = comb(k + 4, 4) * 2**k
    if k >= 1:
        v -= 10 * comb(k + 4, 5) * 2 ** (k - 1)
    if k >= 2:
        v += 30 * comb(k + 4, 6) * 2 ** (k - 2)
    v = 2 * v if k % 2 == 0 else 0
    v += {0: -2, 2: 60}.get(k, 0)
    return v


_N_REP = 16
assert all(_rep_series_coefficient(k) == 0 for k in range(6))
REP_COEF = np.array([float(_rep_series_coefficient(6 + 2 * j)) for j in range(_N_REP)])
REP_COEF_D1 = np.array([(12 + 2 * j) * REP_COEF[j] for j in range(_N_REP)])
REP_COEF_D2 = np.array([(12 + 2 * j) * (13 + 2 * j) * REP_COEF[j] for j in range(_N_REP)])

#: Beyond FAR_START·R the attraction is evaluated from r² in the variable w.
FAR_START = 4.0
#: Beyond SERIES_START·R the repulsion is evaluated from its series.
SERIES_START = 10.0

# Layout of the parameter vector the kernels take (precomputed once, as LAMMPS init_one).
P_RADIUS, P_KREP, P_KATT, P_RREP2, P_RFAR2, P_RSERIES = range(6)
N_PARAMS = 6


@jit(inline="always")
def _w_series(v):
    """Σ_j W_COEF[j] vʲ (Estrin)."""
    v2 = v * v
    v4 = v2 * v2
    return ((_W0 + _W1 * v) + v2 * (_W2 + _W3 * v)
            + v4 * ((_W4 + _W5 * v) + v2 * (_W6 + _W7 * v)) + v4 * v4 * (_W8 + _W9 * v))


@jit
def _horner(coef, t):
    s = 0.0
    for m in range(coef.shape[0] - 1, -1, -1):
        s = s * t + coef[m]
    return s


@jit(inline="always")
def pair_inverses(r, R):
    """1/(r − 2R), 1/(r + 2R), 1/r from one division."""
    h = r - 2.0 * R
    rp = r + 2.0 * R
    inv = 1.0 / (h * rp * r)
    return rp * r * inv, h * r * inv, h * rp * inv


@jit(inline="always")
def repulsion_direct(R, krep, ih, ip, ir, order):
    """U_R, U_R'/r, U_R'' from the partial-fraction form (r ≤ 10R)."""
    ih2 = ih * ih
    ip2 = ip * ip
    ir2 = ir * ir
    ih5 = ih2 * ih2 * ih
    ip5 = ip2 * ip2 * ip
    ir5 = ir2 * ir2 * ir
    R2 = R * R
    s0 = (ih5 * (1.0 - 10.0 * R * ih + 30.0 * R2 * ih2)
          + ip5 * (1.0 + 10.0 * R * ip + 30.0 * R2 * ip2)
          - 2.0 * ir5 + 60.0 * R2 * ir5 * ir2)
    u = krep * s0 * ir
    g = 0.0
    d2u = 0.0
    if order >= 1:
        ih6 = ih5 * ih
        ip6 = ip5 * ip
        ir6 = ir5 * ir
        s1 = (-ih6 * (5.0 - 60.0 * R * ih + 210.0 * R2 * ih2)
              - ip6 * (5.0 + 60.0 * R * ip + 210.0 * R2 * ip2)
              + 10.0 * ir6 - 420.0 * R2 * ir6 * ir2)
        g = krep * (s1 - s0 * ir) * ir2
        if order >= 2:
            s2 = (ih6 * ih * (30.0 - 420.0 * R * ih + 1680.0 * R2 * ih2)
                  + ip6 * ip * (30.0 + 420.0 * R * ip + 1680.0 * R2 * ip2)
                  - 60.0 * ir6 * ir + 3360.0 * R2 * ir6 * ir * ir2)
            d2u = krep * (s2 - 2.0 * s1 * ir + 2.0 * s0 * ir2) * ir
    return u, g, d2u


@jit(inline="always")
def _repulsion_series(R, krep, ir, order):
    """U_R, U_R'/r, U_R'' from the tail series (r > 10R)."""
    ir2 = ir * ir
    t = R * R * ir2
    ir6t3 = ir2 * ir2 * ir2 * t * t * t
    u = krep * ir6t3 * _horner(REP_COEF, t)
    g = 0.0
    d2u = 0.0
    if order >= 1:
        g = -krep * ir6t3 * ir2 * _horner(REP_COEF_D1, t)
        if order >= 2:
            d2u = krep * ir6t3 * ir2 * _horner(REP_COEF_D2, t)
    return u, g, d2u


@jit(inline="always")
def far_attraction(r2, R, katt, order):
    """U_A, U_A'/r, U_A'' (eV, eV/Å², eV/Å²) from r² alone; valid for r ≥ 4R (w² ≤ 1/49).

    Branch-free, so that bulk loops over many far pairs vectorise.
    """
    R2 = R * R
    w = 2.0 * R2 / (r2 - 2.0 * R2)
    w2 = w * w
    u = -2.0 * katt * w * w2 * _w_series(w2)
    g = 0.0
    d2u = 0.0
    if order >= 1:
        iq = 1.0 / (1.0 - w2)
        g = 4.0 * katt / R2 * w2 * w2 * iq * iq
        if order >= 2:
            d2u = -g * (7.0 + w) * (1.0 + w) * iq
    return u, g, d2u


@jit(inline="always")
def everaers_pair(r2, r, p, order):
    """Everaers potential of one pair: (U eV, U'/r eV/Å², U'' eV/Å²).

    ``r2`` is the squared centre distance (Å²); ``r`` the distance (Å) when the caller has it
    exactly, or ≤ 0 to have it derived from ``r2`` where needed (the bulk loops: beyond 4R and
    ``r_rep`` no square root is taken).  ``order`` 0: energy only; 1: and U'/r; 2: and U''.
    Derivatives not asked for are returned as 0.  ``p`` from :meth:`Everaers.params`.
    """
    R = p[P_RADIUS]
    katt = p[P_KATT]
    krep = p[P_KREP]
    g = 0.0
    d2u = 0.0
    if r2 >= p[P_RFAR2]:
        u, g, d2u = far_attraction(r2, R, katt, order)
        if r2 >= p[P_RREP2]:
            return u, g, d2u
        if r <= 0.0:
            r = sqrt(r2)
        if r > p[P_RSERIES]:
            ur, gr, d2ur = _repulsion_series(R, krep, 1.0 / r, order)
        else:
            ih, ip, ir = pair_inverses(r, R)
            ur, gr, d2ur = repulsion_direct(R, krep, ih, ip, ir, order)
        return u + ur, g + gr, d2u + d2ur
    if r <= 0.0:
        r = sqrt(r2)
    if r <= 2.0 * R:
        return inf, -inf, inf
    return near_pair(r, R, katt, krep, r2 < p[P_RREP2], order)


@jit(inline="always")
def near_pair(r, R, katt, krep, rep, order):
    """U, U'/r, U'' for 2R < r < 4R (with the repulsion if ``rep``): the attraction from the
    exact gap, the repulsion in partial fractions.  Branch-free for literal ``rep`` and
    ``order``, so that the bulk loop over near pairs has no branch but the logarithm's."""
    ih, ip, ir = pair_inverses(r, R)
    ir2 = ir * ir
    y = 4.0 * R * R * ir2
    y3 = y * y * y
    omy = (r - 2.0 * R) * (r + 2.0 * R) * ir2  # 1 - y without cancellation
    iomy = r * r * ih * ip
    u = -katt * (0.5 * y * iomy + 0.5 * y + log(omy))
    g = 0.0
    d2u = 0.0
    if order >= 1:
        g = katt * y3 * ir2 * iomy * iomy
        if order >= 2:
            d2u = -katt * y3 * (7.0 - 3.0 * y) * ir2 * iomy * iomy * iomy
    if not rep:
        return u, g, d2u
    ur, gr, d2ur = repulsion_direct(R, krep, ih, ip, ir, order)
    return u + ur, g + gr, d2u + d2ur


@jit
def everaers_single(r, p, order):
    """(U eV, dU/dr eV/Å, d²U/dr² eV/Å²) at centre distance ``r`` (Å), like LAMMPS ``single``."""
    u, g, d2u = everaers_pair(r * r, r, p, order)
    if u == inf:
        return inf, -inf, inf
    return u, g * r, d2u


@jit
def _everaers_array(r, p, order, out):
    for k in range(r.shape[0]):
        u, du, d2u = everaers_single(r[k], p, order)
        out[k] = u if order == 0 else (du if order == 1 else d2u)


class Everaers:
    """Everaers colloid potential between two spheres, as a pair-potential object.

    Parameters
    ----------
    radius : float or (float, float)
        Sphere radius R, Å (paper: 500 Å).  The signature takes a pair of radii too; both
        must be equal (unequal radii are not implemented).
    sigma : float
        Lennard-Jones length σ of the constituent atoms, Å (default for carbon black: 3.4 Å,
        :data:`ase_vdwcomposite.units.PAPER_SIGMA`).
    hamaker : float
        Hamaker constant A, eV (paper: 1e-19 J = 0.6242 eV).

    ``energy(r)``, ``first_derivative(r)`` and ``second_derivative(r)`` take centre distances
    r in Å (any array shape) and return eV, eV/Å, eV/Å² without a cutoff.  r ≤ 2R gives +inf
    energy.  :meth:`single` evaluates one pair, like LAMMPS ``Pair::single``.
    """

    def __init__(self, radius, sigma, hamaker):
        radii = np.atleast_1d(np.asarray(radius, dtype=float))
        if radii.size not in (1, 2):
            raise ValueError(f"radius must be one value or a pair, got {plain(radius)}")
        if radii.size == 2 and radii[0] != radii[1]:
            raise NotImplementedError(
                f"unequal radii {tuple(radii)} Å are not implemented yet; "
                "give one radius (both spheres equal)")
        _check_positive(radius=radii[0], sigma=sigma, hamaker=hamaker)
        self.radius = float(radii[0])
        self.sigma = float(sigma)
        self.hamaker = float(hamaker)
        p = np.empty(N_PARAMS)
        p[P_RADIUS] = self.radius
        p[P_KREP] = self.hamaker * self.sigma**6 / 37800.0
        p[P_KATT] = self.hamaker / 6.0
        p[P_RSERIES] = SERIES_START * self.radius
        p[P_RFAR2] = (FAR_START * self.radius) ** 2
        p[P_RREP2] = inf
        self.r_rep = _negligible_repulsion_start(tuple(p))
        p[P_RREP2] = self.r_rep**2
        self._p = p

    @property
    def params(self):
        """Parameter vector for the numba kernels (read-only copy)."""
        return self._p.copy()

    @property
    def contact(self):
        """Centre distance at contact, 2R, Å."""
        return 2.0 * self.radius

    def _eval(self, r, order):
        r = np.asarray(r, dtype=float)
        out = np.empty(r.size)
        _everaers_array(np.ascontiguousarray(r).ravel(), self._p, order, out)
        return out.reshape(r.shape) if r.ndim else out[0]

    def energy(self, r):
        """U(r), eV."""
        return self._eval(r, 0)

    __call__ = energy

    def first_derivative(self, r):
        """dU/dr, eV/Å."""
        return self._eval(r, 1)

    def second_derivative(self, r):
        """d²U/dr², eV/Å²."""
        return self._eval(r, 2)

    def single(self, r):
        """(U, dU/dr, d²U/dr²) of one pair at centre distance ``r`` (Å)."""
        return everaers_single(float(r), self._p, 2)

    def minimum(self):
        """(r_min, U_min): centre distance (Å) and energy (eV) of the well."""
        from scipy.optimize import brentq
        R, s = self.radius, self.sigma
        # dU/dr < 0 at h = 0.1 σ (repulsive wall) and > 0 at 5 σ, for every R/σ ≥ 1 tried
        r = brentq(lambda r: everaers_single(r, self._p, 1)[1],
                   2 * R + 0.1 * s, 2 * R + 5 * s, xtol=1e-14 * R, rtol=1e-15)
        return r, self.energy(r)

    @functools.cached_property
    def well_gap(self):
        """Surface gap r_min − 2R of the well's minimum, Å (1.9304 Å for the paper's
        particles): where an approaching pair comes to rest."""
        return self.minimum()[0] - self.contact

    def __repr__(self):
        return f"Everaers(radius={self.radius!r}, sigma={self.sigma!r}, hamaker={self.hamaker!r})"


def _check_positive(**values):
    for name, v in values.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {plain(v)}")


@functools.lru_cache(maxsize=64)
def _negligible_repulsion_start(params):
    """Smallest r (Å) beyond which |U_R⁽ᵏ⁾| < 2⁻⁵⁶ |U_A⁽ᵏ⁾| for k = 0, 1, 2 on a fine log grid
    out to 10⁴ R (the ratio falls as r⁻⁶ there), times a 10 % margin; inf if never.  Cached on
    the parameter tuple: the scan costs 12 ms and a strain run builds a potential every step."""
    p = np.array(params)
    R = p[P_RADIUS]
    q = p.copy()
    q[P_KREP] = 0.0
    r = 2 * R * (1 + np.logspace(-3, 4, 1400))
    worst = 0.0
    for rk in r:
        full = everaers_single(rk, p, 2)
        att = everaers_single(rk, q, 2)
        ratio = max(abs(f - a) / abs(a) for f, a in zip(full, att))
        if ratio >= 2.0**-56:
            worst = rk
    if worst == r[-1]:
        return inf
    return 1.1 * worst if worst > 0 else 2 * R
