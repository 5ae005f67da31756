"""Everaers–Ejtehadi colloid potential between two spheres (pure math, numba kernels).

U(r) = U_R(r) + U_A(r) for centre distance r between spheres of radius R (equal radii):

    U_A = -A/6 [2R²/(r² − 4R²) + 2R²/r² + ln((r² − 4R²)/r²)]
    U_R =  A σ⁶/(37800 r) [(r² − 14Rr + 54R²)/(r − 2R)⁷ + (r² + 14Rr + 54R²)/(r + 2R)⁷
                          − (2r² − 60R²)/r⁷]

(Everaers & Ejtehadi, PRE 67, 041710 (2003); LAMMPS ``pair_style colloid``, large–large).

The textbook transcription cancels catastrophically in the tail (the attractive bracket is
O(y) term by term but O(y³) in sum, y = 4R²/r²; the repulsive bracket is O(1/r⁵) term by term but
O(R⁶/r¹¹) in sum) and forms r² − 4R² with cancellation near contact.  Here:

* r² − 4R² = (r − 2R)(r + 2R) is formed from the exact gap h = r − 2R;
* the repulsive bracket is rewritten in powers of h, r + 2R and r (partial fractions);
* dU_A/dr = (A/6) y³/(r (1 − y)²) and d²U_A/dr² = −(A/6) y³ (7 − 3y)/(r² (1 − y)³) are
  closed forms free of cancellation;
* beyond r = 10R both U_A and U_R are evaluated from their convergent series
  U_A = −(A/6) Σ_{n≥3} (n − 2)/(2n) yⁿ,   U_R = A σ⁶/(37800 r⁶) Σ_{k≥6, even} c_k (R/r)ᵏ;
* beyond ``r_rep`` (computed per parameter set) the repulsion is below 2⁻⁵⁶ of the attraction
  in value, first and second derivative and is not evaluated at all.

Centre distances r ≤ 2R (overlap) give U = +inf, dU/dr = −inf, d²U/dr² = +inf.
"""
from math import comb, inf, log1p

import numpy as np
from numba import njit

# Series of the attractive bracket: B(y) = y³ Σ_m ATT_COEF[m] yᵐ, ATT_COEF[m] = (m+1)/(2(m+3)).
_N_ATT = 14
ATT_COEF = np.array([(m + 1) / (2.0 * (m + 3)) for m in range(_N_ATT)])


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

#: Beyond SERIES_START·R the series forms are used.
SERIES_START = 10.0

# Layout of the parameter vector the kernels take (precomputed once, as LAMMPS init_one).
P_RADIUS, P_KREP, P_KATT, P_RREP, P_RSERIES = range(5)
N_PARAMS = 5


@njit(cache=True)
def _horner(coef, t):
    s = 0.0
    for m in range(coef.shape[0] - 1, -1, -1):
        s = s * t + coef[m]
    return s


@njit(cache=True)
def everaers_pair(r, p, order):
    """Energy (eV) and, for ``order`` ≥ 1 / ≥ 2, first (eV/Å) and second (eV/Å²) derivative
    of the Everaers potential at centre distance ``r`` (Å); ``p`` from :meth:`Everaers.params`.

    Derivatives not asked for are returned as 0.
    """
    R = p[P_RADIUS]
    h = r - 2.0 * R
    if h <= 0.0:
        return inf, -inf, inf
    krep = p[P_KREP]
    katt = p[P_KATT]
    ir = 1.0 / r
    ir2 = ir * ir
    y = 4.0 * R * R * ir2
    y3 = y * y * y
    series = r > p[P_RSERIES]
    if series:
        omy = 1.0 - y
        u = -katt * y3 * _horner(ATT_COEF, y)
    else:
        rp = r + 2.0 * R
        omy = h * rp * ir2  # 1 - y without cancellation
        u = -katt * (0.5 * y / omy + 0.5 * y + log1p(-y))
    du = 0.0
    d2u = 0.0
    if order >= 1:
        du = katt * y3 * ir / (omy * omy)
        if order >= 2:
            d2u = -katt * y3 * (7.0 - 3.0 * y) * ir2 / (omy * omy * omy)
    if r < p[P_RREP]:
        if series:
            t = 0.25 * y  # (R/r)²
            ir6t3 = ir2 * ir2 * ir2 * t * t * t
            u += krep * ir6t3 * _horner(REP_COEF, t)
            if order >= 1:
                du -= krep * ir6t3 * ir * _horner(REP_COEF_D1, t)
                if order >= 2:
                    d2u += krep * ir6t3 * ir2 * _horner(REP_COEF_D2, t)
        else:
            ih = 1.0 / h
            ip = 1.0 / rp
            ih2 = ih * ih
            ip2 = ip * ip
            ih5 = ih2 * ih2 * ih
            ip5 = ip2 * ip2 * ip
            ir5 = ir2 * ir2 * ir
            R2 = R * R
            s0 = (ih5 * (1.0 - 10.0 * R * ih + 30.0 * R2 * ih2)
                  + ip5 * (1.0 + 10.0 * R * ip + 30.0 * R2 * ip2)
                  - 2.0 * ir5 + 60.0 * R2 * ir5 * ir2)
            u += krep * s0 * ir
            if order >= 1:
                ih6 = ih5 * ih
                ip6 = ip5 * ip
                ir6 = ir5 * ir
                s1 = (-ih6 * (5.0 - 60.0 * R * ih + 210.0 * R2 * ih2)
                      - ip6 * (5.0 + 60.0 * R * ip + 210.0 * R2 * ip2)
                      + 10.0 * ir6 - 420.0 * R2 * ir6 * ir2)
                du += krep * (s1 - s0 * ir) * ir
                if order >= 2:
                    s2 = (ih6 * ih * (30.0 - 420.0 * R * ih + 1680.0 * R2 * ih2)
                          + ip6 * ip * (30.0 + 420.0 * R * ip + 1680.0 * R2 * ip2)
                          - 60.0 * ir6 * ir + 3360.0 * R2 * ir6 * ir * ir2)
                    d2u += krep * (s2 - 2.0 * s1 * ir + 2.0 * s0 * ir2) * ir
    return u, du, d2u


@njit(cache=True)
def _everaers_array(r, p, order, out):
    for k in range(r.shape[0]):
        u, du, d2u = everaers_pair(r[k], p, order)
        out[k] = u if order == 0 else (du if order == 1 else d2u)


class Everaers:
    """Everaers colloid potential between two spheres, as a pair-potential object.

    Parameters
    ----------
    radius : float or (float, float)
        Sphere radius R, Å (paper: 500 Å).  A pair of radii is accepted by the signature so that
        unequal radii can be added later; today both must be equal.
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
            raise ValueError(f"radius must be one value or a pair, got {radius!r}")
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
        p[P_RREP] = inf
        p[P_RREP] = _negligible_repulsion_start(p)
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
        return everaers_pair(float(r), self._p, 2)

    def minimum(self):
        """(r_min, U_min): centre distance (Å) and energy (eV) of the well."""
        from scipy.optimize import brentq
        R, s = self.radius, self.sigma
        # dU/dr < 0 at h = 0.1 σ (repulsive wall) and > 0 at 5 σ, for every R/σ ≥ 1 tried
        r = brentq(lambda r: everaers_pair(r, self._p, 1)[1],
                   2 * R + 0.1 * s, 2 * R + 5 * s, xtol=1e-14 * R, rtol=4e-16)
        return r, self.energy(r)

    def __repr__(self):
        return f"Everaers(radius={self.radius!r}, sigma={self.sigma!r}, hamaker={self.hamaker!r})"


def _check_positive(**values):
    for name, v in values.items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")


def _negligible_repulsion_start(p):
    """Smallest r (Å) beyond which |U_R⁽ᵏ⁾| < 2⁻⁵⁶ |U_A⁽ᵏ⁾| for k = 0, 1, 2 on a fine log grid
    out to 10⁴ R (the ratio falls as r⁻⁶ there), times a 10 % margin; inf if never."""
    R = p[P_RADIUS]
    q = p.copy()
    q[P_KREP] = 0.0
    r = 2 * R * (1 + np.logspace(-3, 4, 1400))
    worst = 0.0
    for k, rk in enumerate(r):
        full = everaers_pair(rk, p, 2)
        att = everaers_pair(rk, q, 2)
        ratio = max(abs(f - a) / abs(a) for f, a in zip(full, att))
        if ratio >= 2.0**-56:
            worst = rk
    if worst == r[-1]:
        return inf
    return 1.1 * worst if worst > 0 else 2 * R
