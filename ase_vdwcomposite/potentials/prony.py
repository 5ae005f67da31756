"""Prony series of a linear viscoelastic bond: relaxation modulus, exact time stepping,
incremental potential.

Relaxation modulus (moduli in eV/Å³ inside; MPa only through :meth:`Prony.from_mpa` /
:meth:`Prony.to_mpa`; times in s)::

    G(t) = G∞ + Σ_k G_k exp(−t/τ_k)

Stress of a bond under a strain history ε(t) (hereditary integral)::

    σ(t) = G∞ ε(t) + Σ_k h_k(t),    h_k(t) = ∫₀ᵗ G_k exp(−(t − s)/τ_k) ε̇(s) ds

**Time stepping** (Simo & Hughes 1998 §10; Abaqus Theory Manual, "viscoelasticity in the time
domain"): for strain linear within a step of length Δt the internal variables update exactly,

    h_k ← a_k h_k + b_k Δε,   a_k = exp(−Δt/τ_k),   b_k = G_k τ_k/Δt (1 − exp(−Δt/τ_k)),

with b_k written as G_k φ(Δt/τ_k), φ(x) = −expm1(−x)/x, so that it stays accurate for
τ_k ≫ Δt (x → 0, φ → 1 − x/2; the textbook 1 − exp(−x) loses every digit at x = 1e-16) and
τ_k ≪ Δt (x → ∞, a_k = 0, b_k → G_k τ_k/Δt: the viscous limit).  Δt = 0 is an instantaneous
jump (a_k = 1, b_k = G_k); τ_k = inf is an elastic arm.

**Incremental potential of one step** (history frozen, ε_n the strain at the start of the step,
η = Σ_k a_k h_k,n the relaxed history, b = Σ_k b_k)::

    W(ε) = ½ G∞ ε² + η (ε − ε_n) + ½ b (ε − ε_n)²         (eV/Å³)

so W'(ε) = G∞ ε + η + b (ε − ε_n) is exactly the stress the update gives at the end of the step
and W''(ε) = G∞ + b the algorithmic tangent.  W is the long-term elastic energy plus the work
done on the relaxing arms during the step; its constant is chosen so that W(ε_n) = ½ G∞ ε_n².
It is what a minimiser should see; the paper's "elastic strain energy" ½ σ ε (per volume) is a
different quantity, reported beside it (:func:`elastic_energy_density`).
"""
from dataclasses import dataclass

import numpy as np

from .. import units
from .._jit import jit
from ..errors import plain

#: The paper's series: G∞ = 1 MPa, G₁ = 10 MPa, τ₁ = 1 s.
PAPER_MPA = dict(g_inf=1.0, g=(10.0,), tau=(1.0,))


def step_coefficients(dt, g_k, tau_k):
    """Exact-update coefficients of one step of length ``dt`` (s).

    Parameters
    ----------
    dt : float
        Step length Δt ≥ 0, s (0: an instantaneous jump).
    g_k, tau_k : array_like (K,)
        Moduli G_k (any unit) and relaxation times τ_k > 0 (s; inf allowed).

    Returns
    -------
    a_k : ndarray (K,)
        Relaxation factors exp(−Δt/τ_k).
    b_k : ndarray (K,)
        Strain-increment moduli G_k τ_k/Δt (1 − exp(−Δt/τ_k)), the unit of ``g_k``.
    """
    dt = float(dt)
    if not (np.isfinite(dt) and dt >= 0):
        raise ValueError(f"time step dt must be a finite non-negative time in s, got {plain(dt)}")
    g_k = np.asarray(g_k, dtype=float)
    x_k = dt / np.asarray(tau_k, dtype=float)  # in [0, inf]
    a_k = np.exp(-x_k)
    with np.errstate(invalid="ignore", divide="ignore"):
        phi_k = np.where(x_k == 0.0, 1.0, -np.expm1(-x_k) / x_k)
    phi_k = np.where(np.isinf(x_k), 0.0, phi_k)
    return a_k, g_k * phi_k


@jit
def incremental(eps, eps_n, eta, g_inf, b):
    """Incremental potential W (eV/Å³), stress W' (eV/Å³) and algorithmic tangent W'' (eV/Å³)
    of one step at strain ``eps``; ``eps_n`` the strain at the start of the step, ``eta`` the
    relaxed history Σ a_k h_k, ``g_inf`` G∞, ``b`` Σ b_k.  Scalars or arrays (vectorised over
    bonds); the one formula the bond kernels use."""
    d = eps - eps_n
    w = 0.5 * g_inf * eps * eps + eta * d + 0.5 * b * d * d
    s = g_inf * eps + eta + b * d
    k = g_inf + b + 0.0 * d
    return w, s, k


def elastic_energy_density(stress, strain):
    """The paper's elastic strain energy density W = ½ σ ε (units of ``stress``)."""
    return 0.5 * np.asarray(stress) * np.asarray(strain)


@dataclass(frozen=True)
class Prony:
    """A Prony series G(t) = G∞ + Σ_k G_k exp(−t/τ_k).

    Parameters
    ----------
    g_inf : float
        Long-term modulus G∞ ≥ 0, eV/Å³.
    g_k : tuple of float
        Moduli G_k ≥ 0 of the relaxing terms, eV/Å³ (any number of terms, also none).
    tau_k : tuple of float
        Relaxation times τ_k > 0, s (inf: an arm that never relaxes).
    """

    g_inf: float
    g_k: tuple = ()
    tau_k: tuple = ()

    def __post_init__(self):
        g_k = tuple(float(x) for x in np.atleast_1d(self.g_k))
        tau_k = tuple(float(x) for x in np.atleast_1d(self.tau_k))
        object.__setattr__(self, "g_inf", float(self.g_inf))
        object.__setattr__(self, "g_k", g_k)
        object.__setattr__(self, "tau_k", tau_k)
        if len(g_k) != len(tau_k):
            raise ValueError(f"Prony series: {len(g_k)} moduli G_k but {len(tau_k)} relaxation "
                             "times tau_k")
        if not (np.isfinite(self.g_inf) and self.g_inf >= 0):
            raise ValueError("G_inf must be a finite modulus >= 0 (eV/Å³), got "
                             f"{plain(self.g_inf)}")
        for k, (g, tau) in enumerate(zip(g_k, tau_k)):
            if not (np.isfinite(g) and g >= 0):
                raise ValueError(f"Prony term {k}: G_k must be a finite modulus >= 0 (eV/Å³), "
                                 f"got {plain(g)}")
            if not (tau > 0):  # nan fails too
                raise ValueError(f"Prony term {k}: tau_k must be a time > 0 in s (inf allowed), "
                                 f"got {plain(tau)}")

    # --- construction at the edges ------------------------------------------------------------
    @classmethod
    def from_mpa(cls, g_inf, g=(), tau=()):
        """Series from moduli in MPa (``g_inf``, ``g``) and times in s (``tau``)."""
        return cls(g_inf * units.MPa, tuple(np.atleast_1d(np.asarray(g, float)) * units.MPa),
                   tuple(np.atleast_1d(np.asarray(tau, float))))

    @classmethod
    def paper(cls):
        """The paper's bonds: G∞ = 1 MPa, G₁ = 10 MPa, τ₁ = 1 s."""
        return cls.from_mpa(**PAPER_MPA)

    def to_mpa(self):
        """``dict(g_inf=MPa, g=(MPa, ...), tau=(s, ...))``."""
        return dict(g_inf=self.g_inf / units.MPa, g=tuple(g / units.MPa for g in self.g_k),
                    tau=self.tau_k)

    def todict(self):
        """Plain dict (eV/Å³, s) that an ASE trajectory stores; :meth:`fromdict` inverts it."""
        return dict(g_inf=self.g_inf, g_k=list(self.g_k), tau_k=list(self.tau_k))

    @classmethod
    def fromdict(cls, d):
        return cls(d["g_inf"], tuple(d["g_k"]), tuple(d["tau_k"]))

    # --- the series -----------------------------------------------------------------------------
    @property
    def nterms(self):
        return len(self.g_k)

    @property
    def g0(self):
        """Instantaneous modulus G₀ = G∞ + Σ G_k, eV/Å³."""
        return self.g_inf + sum(self.g_k)

    @property
    def alpha_k(self):
        """Relative moduli α_k = G_k / G₀."""
        return tuple(g / self.g0 for g in self.g_k) if self.g0 > 0 else tuple(0.0 for _ in self.g_k)

    def modulus(self, t):
        """G(t), eV/Å³, for times t ≥ 0 (s; scalar or array)."""
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.g_inf)
        for g, tau in zip(self.g_k, self.tau_k):
            out = out + g * np.exp(-t / tau)
        return out

    def coefficients(self, dt):
        """``(a_k, b_k)`` of a step of ``dt`` s: see :func:`step_coefficients`."""
        return step_coefficients(dt, self.g_k, self.tau_k)

    def tangent(self, dt):
        """Algorithmic tangent G∞ + Σ b_k of a step of ``dt`` s, eV/Å³."""
        return self.g_inf + float(self.coefficients(dt)[1].sum())

    # --- time stepping (vectorised over bonds, index b) ----------------------------------------
    def update(self, h_bk, deps_b, dt):
        """Internal variables after a step of ``dt`` s with strain increment ``deps_b``
        (linear in time within the step): h_k ← a_k h_k + b_k Δε.  ``h_bk`` (B, K) eV/Å³."""
        a_k, b_k = self.coefficients(dt)
        return np.asarray(h_bk) * a_k + np.asarray(deps_b)[..., None] * b_k

    def stress(self, eps_b, h_bk):
        """σ = G∞ ε + Σ_k h_k, eV/Å³ (the stress at the time the h_k refer to)."""
        return self.g_inf * np.asarray(eps_b) + np.asarray(h_bk).sum(axis=-1)

    def step_potential(self, eps_b, eps_n_b, h_bk, dt):
        """Incremental potential W, stress W' and tangent W'' (eV/Å³) of a step of ``dt`` s
        from the state (ε_n, h_k) at strain ``eps_b`` (see :func:`incremental`)."""
        a_k, b_k = self.coefficients(dt)
        eta = np.asarray(h_bk, dtype=float) @ a_k
        return incremental(np.asarray(eps_b, dtype=float), np.asarray(eps_n_b, dtype=float),
                           eta, self.g_inf, float(b_k.sum()))

    # --- closed forms ---------------------------------------------------------------------------
    def piecewise_linear_stress(self, t, knots_t, knots_eps):
        """Exact σ(t), eV/Å³, for a strain that is piecewise linear through the points
        (``knots_t`` s increasing, ``knots_eps``), ε = 0 before the first knot; a repeated
        time is a jump.  Used to validate the time stepping."""
        t = np.asarray(t, dtype=float)
        kt = np.asarray(knots_t, dtype=float)
        ke = np.asarray(knots_eps, dtype=float)
        eps = np.interp(t, kt, ke, left=0.0) if kt.size else np.zeros_like(t)
        out = self.g_inf * eps
        # jump into the first knot, then segment by segment
        pieces = [(kt[0], kt[0], ke[0])] + [(kt[s], kt[s + 1], ke[s + 1] - ke[s])
                                           for s in range(kt.size - 1)]
        for g, tau in zip(self.g_k, self.tau_k):
            for ta, tb, de in pieces:
                if de == 0.0:
                    continue
                on = t >= ta
                if tb == ta:  # jump de at ta: G e^{-(t-ta)/τ} de
                    out = out + np.where(on, g * de * np.exp(-(t - ta) / tau), 0.0)
                    continue
                rate = de / (tb - ta)
                te = np.minimum(t, tb)
                # ∫_ta^te G e^{-(t-s)/τ} rate ds = G τ rate (e^{-(t-te)/τ} − e^{-(t-ta)/τ})
                val = g * tau * rate * np.exp(-(t - te) / tau) * -np.expm1(-(te - ta) / tau)
                out = out + np.where(on, val, 0.0)
        return out
