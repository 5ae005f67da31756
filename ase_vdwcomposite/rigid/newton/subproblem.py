"""The trust-region subproblem: the minimiser of gᵀp + ½pᵀHp over ‖p‖ ≤ Δ.

Three solvers share one result, :class:`Solution`:

* :func:`trust_region_step` from an eigendecomposition (always works; the fallback);
* :func:`trust_region_step_cholesky`, Moré–Sorensen with dense Cholesky factorisations of
  H + μI, warm-started from the last step's multiplier (:func:`_warm_start`), optionally in
  single precision with one refinement in double;
* :func:`trust_region_step_sparse`, the same with sparse factorisations (SuperLU).

Besides the step, a solution hands out what the landings (:mod:`.landing`) need: the
multiplier μ, a solve with the last factorisation of H + μI, and ``factorise(μ, R, ρ)`` for
H + μI + ρRᵀR.
"""
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg.lapack
import scipy.sparse
import scipy.sparse.linalg

from ..equilibrium import sparse_definite_factor
from ..linalg import cholesky_solve


@dataclass(frozen=True)
class Solution:
    """A solved trust-region subproblem.  ``p`` is None when the factorisations failed (the
    caller falls back to :func:`trust_region_step`); ``indefinite`` is whether H was found
    not positive definite (None: not tested); ``solve`` (b ↦ (H + μI)⁻¹b with the last
    factorisation) and ``factorise`` ((μ, R, ρ) ↦ a solve of H + μI + ρRᵀR, or None where it
    is not definite) are None where the solver has none."""
    p: np.ndarray | None
    predicted: float = np.nan   #: gᵀp + ½pᵀHp, eV
    boundary: bool = False      #: ‖p‖ = Δ (to the tolerance)
    mu: float | None = None     #: the multiplier μ, eV/Å²
    indefinite: bool | None = None
    solve: Callable | None = None
    factorise: Callable | None = None


@dataclass
class _Record:
    """What a Moré–Sorensen iteration learns on its way (the fields of :class:`Solution`)."""
    indefinite: bool | None = True
    mu: float | None = None
    solve: Callable | None = None
    factorise: Callable | None = None

    def solution(self, found=None):
        if found is None:
            return Solution(None, indefinite=self.indefinite, factorise=self.factorise)
        p, predicted, boundary = found
        return Solution(p, predicted, boundary, self.mu, self.indefinite, self.solve,
                        self.factorise)


def trust_region_step(lam, vecs, g, radius):
    """Exact minimiser of gᵀp + ½pᵀHp over ‖p‖ ≤ radius, with H = V diag(lam) Vᵀ.

    Returns a :class:`Solution` (step, predicted change, on the boundary).
    """
    gt = vecs.T @ g
    lmin = lam[0]
    if lmin > 0:
        pt = -gt / lam
        if np.linalg.norm(pt) <= radius:
            return Solution(vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), False)

    def norm(mu):
        return np.linalg.norm(gt / (lam + mu))

    lo = max(0.0, -lmin)
    gnorm = np.linalg.norm(gt)
    # hard case: g (nearly) orthogonal to the lowest eigenvectors
    tiny = lam - lmin <= 1e-12 * max(1.0, abs(lmin))
    if np.linalg.norm(gt[tiny]) <= 1e-14 * max(gnorm, 1e-300):
        safe = lam + lo
        pt = np.where(tiny, 0.0, -gt / np.where(tiny, 1.0, safe))
        rest = radius**2 - pt @ pt
        if rest >= 0:
            pt[np.flatnonzero(tiny)[0]] += np.sqrt(rest)
            return Solution(vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), True)
    hi = lo + gnorm / radius + 1e-300
    mu = hi
    # Newton on 1/‖p(μ)‖ − 1/Δ (convex, monotone), safeguarded by the bracket [lo, hi]
    for _ in range(100):
        q = gt / (lam + mu)
        pn = np.linalg.norm(q)
        phi = 1.0 / pn - 1.0 / radius
        if abs(pn - radius) <= 1e-6 * radius:
            break
        if phi > 0:
            hi = mu
        else:
            lo = mu
        dphi = (q @ (q / (lam + mu))) / pn**3
        step = phi / dphi
        mu_new = mu - step
        mu = mu_new if lo < mu_new < hi else 0.5 * (lo + hi)
    pt = -gt / (lam + mu)
    return Solution(vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), True)


#: Multiples of the last step's multiplier tried when the model is indefinite: the first
#: definite one close above −λ₁ puts |p| ≥ Δ, where the secular Newton iteration converges
#: from below without failed factorisations.
MU_LADDER = np.array([1.0, 1.5, 2.25, 4.0, 16.0])
#: Rungs of 4× the dense subproblem climbs on when the warm start's ladder stays below −λ₁
#: (the model turned far more indefinite: an approaching pair's U'' < 0) before it asks for
#: the lowest eigenpair: at n = 1 200 a failed factorisation costs a few ms, the eigenpair
#: (dsyevr) ~0.1 s
CLIMB_RUNGS = 8
_POTRF, _TRTRS, _SYEVR = (getattr(scipy.linalg.lapack, f"d{name}")
                          for name in ("potrf", "trtrs", "syevr"))
_SPOTRF, _STRTRS = (getattr(scipy.linalg.lapack, f"s{name}") for name in ("potrf", "trtrs"))
#: The refined Newton step's residual ‖g + Hp‖ / ‖g‖ above which it is redone in double (an
#: inexact Newton step with this forcing term still converges superlinearly)
SINGLE_RESIDUAL = 1e-3


def _lowest_eigenpair(h):
    """(λ₁, v₁) of a dense symmetric matrix (LAPACK dsyevr)."""
    w, z, m, _, info = _SYEVR(np.asarray(h, dtype=float), compute_v=1, range="I", il=1, iu=1)
    if info != 0 or m < 1:
        lam, vec = np.linalg.eigh(h)
        return float(lam[0]), vec[:, 0]
    return float(w[0]), z[:, 0]


def trust_region_step_cholesky(h, g, radius, rtol=1e-6, maxiter=50, shift=1e-10, mu0=None,
                               single=False, newton_first=False):
    """The trust-region subproblem of :func:`trust_region_step` by Cholesky factorisations
    (Moré–Sorensen): Newton on 1/‖p(μ)‖ − 1/Δ with p(μ) = −(H + μI)⁻¹g, safeguarded by a
    bracket.  An indefinite H costs one extreme eigenpair (for the bound μ > −λ₁ and the hard
    case) — unless ``mu0``, a multiplier that made H + μ₀I definite (the last one of a slowly
    changing model), starts the iteration: then a failed factorisation only raises the
    bracket's lower end.  Each factorisation costs ~20 µs for 150 coordinates, ``eigh`` 0.5–2 ms.

    Returns a :class:`Solution`, its ``p`` None when the iteration fails (the caller then
    falls back to :func:`trust_region_step`).  ‖p‖ matches ``radius`` to ``rtol``.
    ``shift`` (relative to the largest diagonal entry) is added to H: a small one makes a
    periodic system's exact zero mode definite; 0 when the caller has lifted its zero modes
    (a shift also hides negative curvature smaller than itself).  The solution's
    ``indefinite`` says whether H + shift was not positive definite (None when a warm start
    made the test needless: :func:`_warm_start`).  ``single``:
    factorise in single precision (2× faster at n = 1 200) and refine each step once in
    double; a Newton step (μ = 0) whose residual stays above :data:`SINGLE_RESIDUAL` × ‖g‖ is
    redone in double, and so is a failed factorisation at μ = 0 unless ``mu0`` > 0.
    ``newton_first``: try μ = 0 before the warm start (:func:`_warm_start`).  The solves
    handed out are single-precision ones (the landings' KKT rows hold their
    constraints exactly whatever the solve's error).
    """
    dense = _DenseFactors(h, g, shift, single, mu0)
    solve, last, scale, gnorm = dense.solve, dense.last, dense.scale, dense.gnorm
    rec = _Record(factorise=dense.factorise)

    def done(p, boundary, mu):
        rec.mu = mu
        f = last[0]
        rec.solve = None if f is None else _applier(f)
        return rec.solution((p, float(g @ p + 0.5 * p @ (h @ p)), boundary))

    factor, p, mu, lo = _warm_start(solve, mu0, radius, MU_LADDER, last, done, rec,
                                    newton_first)
    if factor is not None and p is None:  # (the interior Newton step)
        return factor
    if factor is None and lo > 0:  # the warm start's ladder fell short of −λ₁: on up, 4× a rung
        factor, p, mu, lo = _first_definite(solve, lo * 4.0 ** np.arange(1, CLIMB_RUNGS + 1), lo)
    if factor is None:
        lam, v = _lowest_eigenpair(h)
        lo = max(0.0, -lam)
        for bump in (1e-12, 1e-9, 1e-6):
            mu = lo + bump * (lo + scale)
            factor, p = solve(mu)
            if factor is not None:
                break
        if factor is None:
            return rec.solution()
        pn = np.linalg.norm(p)
        if pn < radius:  # hard case: g (nearly) orthogonal to the lowest eigenvector
            # p + τv on the boundary; of the two roots, the one with the lower model value
            b, c = p @ v, pn**2 - radius**2
            disc = np.sqrt(b * b - c)
            cands = [p + (-b + disc) * v, p + (-b - disc) * v]
            return done(min(cands, key=lambda q: g @ q + 0.5 * q @ (h @ q)), True, mu)

    def again(*_):  # the hard case met from above, or no convergence: without the warm start
        if mu0 is None:
            return rec.solution()
        return _merged(rec, trust_region_step_cholesky(h, g, radius, rtol, maxiter, shift,
                                                       single=single))

    return _secular_newton(solve, _qnorm,
                           factor, p, mu, lo, max(lo, mu) + gnorm / radius + 1e-300, radius,
                           rtol, maxiter, scale, done, again)


def _applier(c):
    """b ↦ (H + μI)⁻¹b with a Cholesky factor (single: ~1e-7 × cond relative error)."""
    return lambda b: cholesky_solve(c, b).astype(float, copy=False)


def _qnorm(c, p):
    """‖L⁻¹p‖ with a Cholesky factor L."""
    trtrs = _STRTRS if c.dtype == np.float32 else _TRTRS
    return np.linalg.norm(trtrs(c, p.astype(c.dtype), lower=1)[0])


class _DenseFactors:
    """Cholesky factorisations of H + μI (+ a rank-k term) by LAPACK directly (scipy.linalg's
    wrappers cost more than the work at n = 150), in single precision when ``single``;
    ``last`` (a one-item list) holds the factor of the last successful :meth:`solve`."""

    def __init__(self, h, g, shift, single, mu0):
        self.g, self.shift, self.single, self.mu0 = g, shift, single, mu0
        self.scale = max(float(np.abs(np.diag(h)).max(initial=0.0)), 1e-300)
        self.diag = np.diag_indices(len(h))
        self.gnorm = float(np.linalg.norm(g))
        # Fortran order once: a transposing copy per factorisation cost a third of each
        # (n = 1200)
        self.h_f = np.array(h, dtype=float, order="F")
        self.h_s = self.h_f.astype(np.float32, order="F") if single else self.h_f
        self.last = [None]

    def cholesky(self, mu, extra=None, m=None):
        """The factor of H + μI (+ extra), None if not definite."""
        m = self.h_s if m is None else m
        a = m.copy(order="F")
        a[self.diag] += m.dtype.type(mu + self.shift * self.scale)
        if extra is not None:
            a += extra.astype(m.dtype)
        c, status = (_SPOTRF if m.dtype == np.float32 else _POTRF)(a, lower=1, clean=0,
                                                                     overwrite_a=1)
        return c if status == 0 else None

    def solve(self, mu):
        """(factor, p(μ) = −(H + μI)⁻¹g), or (None, None) where H + μI is not definite."""
        g, h_f, mu0 = self.g, self.h_f, self.mu0
        shifted = self.shift * self.scale
        c = self.cholesky(mu)
        if c is None and self.single and mu == 0 and not (mu0 is not None and mu0 > 0):
            # single precision cannot tell an ill-conditioned definite H (a floppy mode beside
            # stiff contacts) from an indefinite one: near a minimum, ask double precision
            c = self.cholesky(mu, m=h_f)
        if c is None:
            return None, None
        apply = _applier(c)
        p = -apply(g)
        if c.dtype == np.float32:  # one step of iterative refinement in double precision
            p -= apply(g + h_f @ p + (mu + shifted) * p)
            # (a boundary step need not solve its system exactly: the ratio test judges the
            # step it gets, its model value taken in double; the Newton step, μ = 0, must)
            if mu == 0 and not np.linalg.norm(g + h_f @ p + shifted * p) <= \
                    SINGLE_RESIDUAL * self.gnorm:  # too ill-conditioned for single precision
                c = self.cholesky(mu, m=h_f)
                if c is None:
                    return None, None
                p = -_applier(c)(g)
        if np.isfinite(p).all():
            self.last[0] = c
            return c, p
        return None, None

    def factorise(self, mu, rows=None, rho=0.0):
        """A solve of H + μI + ρRᵀR, or None where it is not definite."""
        extra = None
        if rows is not None and rho:
            r = rows.astype(self.h_s.dtype)  # (the rank-k term in the factor's precision)
            extra = (self.h_s.dtype.type(rho) * r.T) @ r
        c = self.cholesky(mu, extra)
        return None if c is None else _applier(c)


def _warm_start(solve, mu0, radius, ladder, last, done, rec, newton_first=False):
    """The start of the Moré–Sorensen iteration shared by the dense and the sparse subproblem.

    Without a warm start (``mu0`` None or ≤ 0) it tries the Newton step, μ = 0.  With one it
    tries the multipliers ``mu0 × ladder`` first, from below, until H + μI is definite.  If
    that step reaches beyond Δ, μ* > μ > 0, and the Newton step cannot be the answer: it is
    not factorised.  (On the 3D target scene μ = 0 failed on nine steps in ten, an indefinite
    model, and a failed sparse one is a whole SuperLU factorisation.)  Otherwise μ = 0 is tried
    as well, and the iteration goes on from the warm start's factor, μ* ≤ μ.
    ``rec.indefinite`` becomes whether H was found indefinite, None when not tested.
    ``last`` (a one-item list) holds the factor the solves hand out.  ``newton_first``: μ = 0
    first, and the warm start only when it is not definite (near a minimum, where the
    Newton step is the likely answer).

    Returns ``(factor, p, mu, lo)``: a definite factor of H + μI and its step with ``lo`` ≤ μ*,
    or factor None when neither start is definite (``lo``: the highest μ that was not), or
    ``(done(...), None, 0, 0)`` for an interior Newton step."""
    lo = mu = 0.0
    factor = p = None
    warm = mu0 is not None and mu0 > 0
    if newton_first and warm:
        factor, p = solve(0.0)
        rec.indefinite = factor is None
        if factor is not None:
            return (done(p, False, 0.0), None, 0.0, 0.0) if np.linalg.norm(p) <= radius \
                else (factor, p, 0.0, 0.0)
        return _first_definite(solve, float(mu0) * ladder)
    if warm:  # (H + μI not definite: neither is H, and μ* > μ)
        factor, p, mu, lo = _first_definite(solve, float(mu0) * ladder)
    rec.indefinite = True if lo > 0 else None
    if warm and (factor is None or np.linalg.norm(p) > radius):
        return factor, p, mu, lo
    kept = (factor, p, mu, last[0])
    f0, p0 = solve(0.0)
    rec.indefinite = f0 is None
    if f0 is not None and np.linalg.norm(p0) <= radius:
        return done(p0, False, 0.0), None, 0.0, 0.0
    if f0 is not None and kept[0] is None:
        return f0, p0, 0.0, 0.0
    if kept[0] is None:
        return None, None, 0.0, 0.0
    last[0] = kept[3]  # on from the warm start, μ* in [0, μ]
    return kept[0], kept[1], kept[2], 0.0


def _first_definite(solve, mus, lo=0.0):
    """The first of the rising multipliers ``mus`` with H + μI definite: ``(factor, p, μ,
    lo)`` from ``solve(μ)``, ``lo`` the last one that was not (the given ``lo`` if none);
    factor None, and μ = lo, when none is."""
    factor = p = None
    mu = lo
    for mu in mus:
        factor, p = solve(mu)
        if factor is not None:
            break
        lo = mu
    return factor, p, mu, lo


def _inside(lo, hi):
    """The safeguard of the secular iteration for a Newton step that leaves the bracket
    [lo, hi] (Moré and Sorensen 1983): max(√(lo·hi), 10⁻³·hi) instead of the midpoint.  From
    above, μ may have to fall by 10³ (after an accepted step that formed contacts), which
    bisection took ten factorisations for.  (After a failed factorisation the midpoint stays:
    falling geometrically there too took ~10 % more iterations on the README's main job.)"""
    return max(np.sqrt(lo * hi), 1e-3 * hi)


def _secular_newton(solve, qnorm, factor, p, mu, lo, hi, radius, rtol, maxiter, scale, done,
                    hard, geometric=True):
    """The Moré–Sorensen iteration shared by the dense and the sparse subproblem: Newton on
    1/‖p(μ)‖ − 1/Δ within the bracket [lo, hi] from a definite ``factor`` of H + μI and its
    step p; ``solve(μ)`` → (factor or None, p), ``qnorm(factor, p)`` = ‖L⁻¹p‖.  Returns
    ``done(p, True, μ)`` once ‖p‖ = Δ to ``rtol``, else ``hard(p, μ)`` when the bracket
    collapses (the hard case) or after ``maxiter`` steps.  ``geometric``: a Newton step that
    leaves the bracket falls by :func:`_inside`, else to the midpoint (the sparse subproblem:
    a failed factorisation there costs a whole SuperLU one, where a failed dense Cholesky
    stops at its first non-positive pivot)."""
    for _ in range(maxiter):
        pn = np.linalg.norm(p)
        if abs(pn - radius) <= rtol * radius:
            return done(p, True, mu)
        if pn > radius:
            lo = mu
        else:
            hi = mu
        if hi - lo <= 1e-13 * (hi + scale):
            return hard(p, mu)
        q = qnorm(factor, p)  # 0 with p = 0 (a zero gradient at a saddle): no Newton step
        mu_new = mu + (pn / q) ** 2 * (pn - radius) / radius if q > 0 else np.nan
        if lo < mu_new < hi:
            mu = mu_new
        else:
            mu = _inside(lo, hi) if geometric else 0.5 * (lo + hi)
        last = p
        factor, p = solve(mu)
        while factor is None:  # μ ≤ −λ₁ (or rounding just above it): raise the lower end
            lo = mu
            mu = 0.5 * (lo + hi)
            if hi - lo <= 1e-13 * (hi + scale):
                return hard(last, mu)
            factor, p = solve(mu)
    return hard(p, mu)


def trust_region_step_sparse(h, g, radius, rtol=1e-3, maxiter=50, mu0=None,
                             newton_first=False):
    """:func:`trust_region_step_cholesky` for a sparse ``h`` (positive semi-definite or not,
    no exact zero modes: pin them first): Moré–Sorensen with sparse factorisations of
    H + μI, ‖L⁻¹p‖² = pᵀ(H + μI)⁻¹p taken from one more solve.  An indefinite H without a
    usable ``mu0`` is bracketed by raising μ (×4 from ‖g‖/Δ) until H + μI is definite; the
    hard case (and an iteration that does not converge) takes the lowest eigenvector
    (``eigsh``).  Returns a :class:`Solution` (``p`` None when the iteration fails);
    ``newton_first`` as there."""
    h = scipy.sparse.csc_matrix(h)
    n = h.shape[0]
    eye = scipy.sparse.identity(n, format="csc")
    scale = max(float(np.abs(h.diagonal()).max(initial=0.0)), 1e-300)
    rec = _Record()
    g = np.asarray(g, dtype=float)
    gnorm = float(np.linalg.norm(g))

    last = [None]

    def solve(mu):
        lu = sparse_definite_factor((h + mu * eye).tocsc() if mu else h)
        if lu is None:
            return None, None
        p = -lu.solve(g)
        if np.isfinite(p).all():
            last[0] = lu
            return lu, p
        return None, None

    def factorise(mu, rows=None, rho=0.0):  # a solve of H + μI + ρRᵀR, or None
        a = h + mu * eye
        if rows is not None and rho:
            r = scipy.sparse.csr_matrix(rows)
            a = a + rho * (r.T @ r)
        lu = sparse_definite_factor(a.tocsc())
        return None if lu is None else lu.solve

    rec.factorise = factorise

    def done(p, boundary, mu):
        rec.mu = mu
        rec.solve = None if last[0] is None else last[0].solve
        return rec.solution((p, float(g @ p + 0.5 * p @ (h @ p)), boundary))

    lu, p, mu, lo = _warm_start(solve, mu0, radius, np.ones(1), last, done, rec,
                                newton_first)
    if lu is not None and p is None:  # (the interior Newton step)
        return lu
    if lu is None:
        start = 4.0 * lo if lo > 0 else gnorm / radius + 1e-12 * scale
        lu, p, mu, lo = _first_definite(solve, start * 4.0 ** np.arange(40), lo)
        if lu is None:
            return rec.solution()

    def hard(p, mu):  # the bracket collapsed at −λ₁: along the lowest eigenvector
        lam, v = scipy.sparse.linalg.eigsh(h, k=1, which="SA", tol=1e-10, maxiter=100 * n)
        v = v[:, 0]
        pn = np.linalg.norm(p)
        b, c = p @ v, pn**2 - radius**2
        if b * b - c < 0:
            return rec.solution()
        disc = np.sqrt(b * b - c)
        cands = [p + (-b + disc) * v, p + (-b - disc) * v]
        return done(min(cands, key=lambda q: g @ q + 0.5 * q @ (h @ q)), True, mu)

    return _secular_newton(solve, lambda lu, p: np.sqrt(p @ lu.solve(p)), lu, p, mu, lo,
                           max(lo, mu) + gnorm / radius + 1e-300, radius, rtol, maxiter, scale,
                           done, hard, geometric=False)


def _merged(rec, sol):
    """``sol`` (a restart's solution) as the record of the first attempt sees it: the
    restart's fields where it set them."""
    rec.indefinite = sol.indefinite
    rec.factorise = sol.factorise
    if sol.p is None:
        return rec.solution()
    return sol
