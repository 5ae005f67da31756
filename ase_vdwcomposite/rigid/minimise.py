"""Quasi-static equilibrium of rigid aggregates: energy minimisation over rigid-body coordinates.

Convergence is the paper's test, ‖g‖₂ ≤ gtol, over all rigid-body coordinates, with rotations
scaled by a length L (default the particle radius R): g = (−F_a, −τ_a / L) per aggregate, in
eV/Å.  So gtol = 0.01 means forces of 0.01 eV/Å and torques of 0.01 eV/Å · L, in 2-norm over the
whole system.

Methods (``method=``):

* ``"auto"`` (default): ``"lbfgs"`` while it makes progress, then ``"newton"`` from where it
  stopped.  On System 1 at gtol 0.01 L-BFGS was the fastest method (5–10× faster than Newton,
  with the same continuation error; ``benchmarks/bench_minimise.py``) but it can stall at tight
  tolerances, where Newton converges.
* ``"newton"``: trust-region Newton on the analytic reduced Hessian; the trust-region
  subproblem is solved exactly in the eigenbasis (Moré–Sorensen, hard case included), a dense
  method for up to a few thousand coordinates.  Every step is shortened so that no pair of
  particles can close more than half its gap along the step's whole path (translation plus the
  arc of the rotation): no overlap and no passing through, by construction.
* ``"lbfgs"``: limited-memory BFGS with a backtracking (Armijo) line search whose first trial
  is capped by the same step bound; no Hessian, for large systems.
* ``"trust-exact"``, ``"trust-krylov"``, ``"trust-ncg"``: scipy's trust-region methods on the
  same coordinates (the Krylov and Newton-CG ones on the sparse Hessian), with the step bound
  applied as a barrier: an unsafe trial point has infinite energy, so it is rejected.
  (scipy's L-BFGS-B is not offered: its line search cannot cross such a barrier.)
"""
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.sparse
from threadpoolctl import ThreadpoolController

from ..errors import OverlapError
from .bodies import left_jacobian, rotation_matrices
from .system import RigidSystem

_CONTROLLER = []


def blas_single_thread():
    """Context limiting BLAS to one thread (the controller, whose library scan costs ~2 ms, is
    made once)."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1, user_api="blas")


METHODS = ("auto", "newton", "lbfgs", "trust-exact", "trust-krylov", "trust-ncg")


@dataclass
class MinimiseResult:
    """Outcome of :func:`minimise`.

    ``status`` is ``"converged"``, ``"step limit"`` or ``"no progress"``; ``converged`` is True
    only when ‖g‖₂ ≤ gtol was measured at the returned state.
    """
    converged: bool
    status: str
    message: str
    gradient_norm: float    #: ‖g‖₂ at the returned state, eV/Å
    energy: float           #: eV
    nit: int                #: iterations (trial steps)
    nfev: int               #: energy + force evaluations
    nhev: int               #: Hessian evaluations
    method: str
    gtol: float
    wall_time: float        #: s
    min_gap: float = np.nan  #: smallest surface gap between aggregates at the end, Å
    history: list = field(default_factory=list)  #: (energy, ‖g‖) after each accepted step

    def __str__(self):
        return (f"{self.method}: {self.status} after {self.nit} iterations ({self.nfev} "
                f"evaluations, {self.nhev} Hessians, {self.wall_time:.3g} s): ‖g‖ = "
                f"{self.gradient_norm:.3g} eV/Å (gtol {self.gtol:g}), E = {self.energy:.10g} eV")


def minimise(atoms, gtol=0.01, method="auto", maxiter=10000, *, length=None, fraction=0.5,
             callback=None, trust_radius=10.0, max_trust_radius=1000.0):
    """Minimise the energy of ``atoms`` over the rigid-body coordinates of its aggregates.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.CompositeCalculator`; aggregates from the attached
        :class:`~ase_vdwcomposite.RigidAggregates` or the tags.  Updated in place.
    gtol : float
        Convergence: ‖g‖₂ ≤ gtol, eV/Å (torques divided by ``length``).
    method : str
        One of :data:`METHODS` (default ``"auto"``: L-BFGS, then Newton if it stalls).
    maxiter : int
        Iteration limit (then ``status == "step limit"``).
    length : float, optional
        Rotation length scale L, Å (default: the particle radius).
    fraction : float
        Largest fraction of any pair's gap a step may close (0 < fraction < 1; default 0.5).
    callback : callable, optional
        ``callback(system, result_so_far)`` after every accepted step.
    trust_radius, max_trust_radius : float
        Initial and largest trust radius of the Newton method, Å.

    Returns
    -------
    MinimiseResult

    Raises :class:`~ase_vdwcomposite.OverlapError` before any work when the start overlaps.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (np.isfinite(gtol) and gtol > 0):
        raise ValueError(f"gtol must be a positive gradient norm in eV/Å, got {gtol!r}")
    if not (0 < fraction < 1):
        raise ValueError(f"fraction must lie in (0, 1), got {fraction!r}")
    if int(maxiter) < 0:
        raise ValueError(f"maxiter must be >= 0, got {maxiter!r}")
    system = RigidSystem(atoms, length)
    t0 = time.perf_counter()
    # the dense algebra is small: BLAS threads only contend (7× slower eigh on 2 busy cores)
    with blas_single_thread():
        if method == "newton":
            res = _newton(system, gtol, int(maxiter), fraction, callback, trust_radius,
                          max_trust_radius)
        elif method == "lbfgs":
            res = _lbfgs(system, gtol, int(maxiter), fraction, callback)
        elif method == "auto":
            res = _lbfgs(system, gtol, int(maxiter), fraction, callback, patience=500)
            if not res.converged and res.nit < int(maxiter):
                first = res
                res = _newton(system, gtol, int(maxiter) - first.nit, fraction, callback,
                              trust_radius, max_trust_radius)
                res.nit += first.nit
                res.history = first.history + res.history
                res.message += f" (lbfgs: {first.nit} iterations, {first.status}; then newton)"
            res.method = "auto"
        else:
            res = _scipy(system, gtol, int(maxiter), method, fraction, callback)
    system.write()
    res.wall_time = time.perf_counter() - t0
    res.nfev, res.nhev = system.nevaluations, system.nhessians
    return res


# --- Newton trust region ---------------------------------------------------------------------
def trust_region_step(lam, vecs, g, radius):
    """Exact minimiser of gᵀp + ½pᵀHp over ‖p‖ ≤ radius, with H = V diag(lam) Vᵀ.

    Returns ``(p, predicted change, on_boundary)``.
    """
    gt = vecs.T @ g
    lmin = lam[0]
    if lmin > 0:
        pt = -gt / lam
        if np.linalg.norm(pt) <= radius:
            return vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), False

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
            return vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), True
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
    return vecs @ pt, float(gt @ pt + 0.5 * (lam * pt) @ pt), True


class NewtonTrustRegion:
    """Trust-region Newton iterations on a :class:`RigidSystem` (see the module docstring).

    ``step()`` makes one trial step and returns whether it was accepted; ``gradient_norm``
    and ``energy`` describe the current (accepted) state.
    """

    def __init__(self, system, fraction=0.5, radius=10.0, max_radius=1000.0):
        self.system, self.fraction = system, fraction
        self.radius, self.max_radius = float(radius), float(max_radius)
        self.energy, forces, hess = system.evaluate(hessian=True)
        self._take(forces, hess)
        self.rejections = 0
        self.alpha = 1.0

    def _take(self, forces, hess):
        arms = self.system.arms()
        self.g = self.system.gradient(forces, arms)
        self.h = self.system.hessian(hess, forces, arms)
        self.gradient_norm = float(np.linalg.norm(self.g))

    @property
    def stuck(self):
        return self.radius < 1e-10 or self.rejections > 60

    def step(self):
        system, g, h = self.system, self.g, self.h
        sol = trust_region_step_cholesky(h, g, self.radius)
        if sol is None:  # the factorisations failed: the eigendecomposition always works
            lam, vecs = np.linalg.eigh(h)
            sol = trust_region_step(lam, vecs, g, self.radius)
        p, _, boundary = sol
        alpha, _ = system.step_bound(p, self.fraction)
        self.alpha = alpha
        if alpha < 1.0:
            p = alpha * p
            boundary = False
        pred = float(g @ p + 0.5 * p @ (h @ p))
        centres, rotations = system.moved(p)
        try:
            e_new, f_new, hess_new = system.evaluate(centres, rotations, hessian=True)
        except OverlapError:  # excluded by the step bound; a rejection if it happens
            e_new = np.inf
        actual = e_new - self.energy
        scale = 1e-13 * max(1.0, abs(self.energy))
        if abs(pred) < scale and np.isfinite(e_new):
            rho = 1.0 if actual <= scale else -1.0  # rounding level: judge by the sign only
        else:
            rho = actual / pred if pred < 0 else -1.0
        if rho < 0.25:
            self.radius = 0.25 * float(np.linalg.norm(p))
        elif rho > 0.75 and boundary:
            self.radius = min(2.0 * self.radius, self.max_radius)
        if rho > 1e-4 and np.isfinite(e_new):
            system.accept(centres, rotations)
            self.energy = e_new
            self._take(f_new, hess_new)
            self.rejections = 0
            return True
        self.rejections += 1
        return False


def trust_region_step_cholesky(h, g, radius, rtol=1e-6, maxiter=50):
    """The trust-region subproblem of :func:`trust_region_step` by Cholesky factorisations
    (Moré–Sorensen): Newton on 1/‖p(μ)‖ − 1/Δ with p(μ) = −(H + μI)⁻¹g, safeguarded by a
    bracket.  An indefinite H costs one extreme eigenpair (for the bound μ > −λ₁ and the hard
    case) instead of the full eigendecomposition; a definite H costs a few factorisations,
    ~0.1 ms each for 150 coordinates against 2.6 ms for ``eigh``.

    Returns ``(p, predicted change, on_boundary)``, or None when the iteration fails (the
    caller then falls back to :func:`trust_region_step`).  ‖p‖ matches ``radius`` to ``rtol``.
    """
    n = len(h)
    # a periodic system's total translation is a zero mode (g has no component along it): a
    # relative shift of 1e-10 makes H definite without changing the step measurably
    scale = max(float(np.abs(np.diag(h)).max(initial=0.0)), 1e-300)
    eye = np.eye(n)

    def solve(mu):
        try:
            factor = scipy.linalg.cho_factor(h + (mu + 1e-10 * scale) * eye, lower=True,
                                             check_finite=False)
        except np.linalg.LinAlgError:
            return None, None
        p = -scipy.linalg.cho_solve(factor, g, check_finite=False)
        return (factor, p) if np.isfinite(p).all() else (None, None)

    def done(p, boundary):
        return p, float(g @ p + 0.5 * p @ (h @ p)), boundary

    gnorm = float(np.linalg.norm(g))
    factor, p = solve(0.0)
    if factor is not None:
        if np.linalg.norm(p) <= radius:
            return done(p, False)
        lo, mu = 0.0, 0.0
    else:
        lam, vec = scipy.linalg.eigh(h, subset_by_index=[0, 0], check_finite=False)
        lo = max(0.0, -float(lam[0]))
        v = vec[:, 0]
        for bump in (1e-12, 1e-9, 1e-6):
            mu = lo + bump * (lo + scale)
            factor, p = solve(mu)
            if factor is not None:
                break
        if factor is None:
            return None
        pn = np.linalg.norm(p)
        if pn < radius:  # hard case: g (nearly) orthogonal to the lowest eigenvector
            # p + τv on the boundary; of the two roots, the one with the lower model value
            b, c = p @ v, pn**2 - radius**2
            disc = np.sqrt(b * b - c)
            cands = [p + (-b + disc) * v, p + (-b - disc) * v]
            return done(min(cands, key=lambda q: g @ q + 0.5 * q @ (h @ q)), True)
    hi = lo + gnorm / radius + 1e-300
    for _ in range(maxiter):
        pn = np.linalg.norm(p)
        if abs(pn - radius) <= rtol * radius:
            return done(p, True)
        if pn > radius:
            lo = mu
        else:
            hi = mu
        q = scipy.linalg.solve_triangular(factor[0], p, lower=True, check_finite=False)
        mu_new = mu + (pn / np.linalg.norm(q)) ** 2 * (pn - radius) / radius
        mu = mu_new if lo < mu_new < hi else 0.5 * (lo + hi)
        factor, p = solve(mu)
        if factor is None:  # rounding just above −λ₁: move up inside the bracket
            lo = mu
            mu = 0.5 * (lo + hi)
            factor, p = solve(mu)
            if factor is None:
                return None
    return None


def _finished(res, gnorm, gtol, maxiter):
    """Record ‖g‖ and stop (True) on convergence or at the iteration limit."""
    res.gradient_norm = gnorm
    if gnorm <= gtol:
        res.converged, res.status = True, "converged"
        res.message = f"‖g‖ = {gnorm:.3g} ≤ gtol = {gtol:g} eV/Å"
        return True
    if res.nit >= maxiter:
        res.status = "step limit"
        res.message = f"step limit: {maxiter} iterations, ‖g‖ = {gnorm:.3g} eV/Å"
        return True
    return False


def _newton(system, gtol, maxiter, fraction, callback, radius, max_radius):
    opt = NewtonTrustRegion(system, fraction, radius, max_radius)
    res = MinimiseResult(False, "step limit", "", opt.gradient_norm, opt.energy, 0, 0, 0,
                         "newton", gtol, 0.0)
    while True:
        gnorm = opt.gradient_norm
        res.energy = opt.energy
        if _finished(res, gnorm, gtol, maxiter):
            break
        if opt.stuck:
            res.status = "no progress"
            res.message = (f"no progress: {opt.rejections} rejected steps in a row, trust "
                           f"radius {opt.radius:.3g} Å, ‖g‖ = {gnorm:.3g} eV/Å")
            break
        res.nit += 1
        if opt.step():
            res.history.append((opt.energy, opt.gradient_norm, opt.alpha, opt.radius))
            if callback is not None:
                callback(system, res)
    res.min_gap = system.smallest_gap()
    return res


# --- L-BFGS ------------------------------------------------------------------------------------
def _lbfgs(system, gtol, maxiter, fraction, callback, memory=20, curvature=1.0, patience=None):
    """L-BFGS over rigid-body coordinates (re-based at every accepted point; s and y are in the
    world frame, so pairs stay consistent to first order).  ``curvature`` (eV/Å²) sets the
    first step −g / curvature.  With ``patience``, stops (no progress) when ‖g‖ has not reached
    a new low for that many iterations."""
    energy, forces, _ = system.evaluate()
    g = system.gradient(forces, system.arms())
    res = MinimiseResult(False, "step limit", "", float(np.linalg.norm(g)), energy, 0, 0, 0,
                         "lbfgs", gtol, 0.0)
    pairs = []
    fails = 0
    best, best_at = np.inf, 0
    while True:
        gnorm = float(np.linalg.norm(g))
        res.gradient_norm, res.energy = gnorm, energy
        if gnorm < best:
            best, best_at = gnorm, res.nit
        if patience is not None and res.nit - best_at > patience and gnorm > gtol:
            res.status = "no progress"
            res.message = (f"no progress: ‖g‖ ({gnorm:.3g} eV/Å) has not fallen below "
                           f"{best:.3g} for {patience} iterations")
            break
        if _finished(res, gnorm, gtol, maxiter):
            break
        if fails > 3:
            res.status = "no progress"
            res.message = f"no progress: line search failed, ‖g‖ = {gnorm:.3g} eV/Å"
            break
        res.nit += 1
        q = g.copy()
        coef = []
        for s_, y_, rho in reversed(pairs):
            a = rho * (s_ @ q)
            coef.append(a)
            q -= a * y_
        gamma = (pairs[-1][0] @ pairs[-1][1]) / (pairs[-1][1] @ pairs[-1][1]) if pairs \
            else 1.0 / curvature
        r = gamma * q
        for (s_, y_, rho), a in zip(pairs, reversed(coef)):
            r += s_ * (a - rho * (y_ @ r))
        d = -r
        slope = float(g @ d)
        if slope >= 0:
            pairs.clear()
            d, slope = -g / curvature, -float(g @ g) / curvature
        alpha, _ = system.step_bound(d, fraction)
        t = min(1.0, alpha)
        for _ in range(40):
            centres, rotations = system.moved(t * d)
            try:
                e_new, f_new, _ = system.evaluate(centres, rotations)
            except OverlapError:
                e_new = np.inf
            if e_new <= energy + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            fails += 1
            pairs.clear()
            continue
        fails = 0
        system.accept(centres, rotations)
        g_new = system.gradient(f_new, system.arms())
        s_, y_ = t * d, g_new - g
        sy = float(s_ @ y_)
        if sy > 1e-12 * float(np.linalg.norm(s_) * np.linalg.norm(y_)):
            pairs.append((s_, y_, 1.0 / sy))
            if len(pairs) > memory:
                pairs.pop(0)
        energy, g = e_new, g_new
        res.history.append((energy, float(np.linalg.norm(g)), t, np.nan))
        if callback is not None:
            callback(system, res)
    res.min_gap = system.smallest_gap()
    return res


# --- scipy methods ---------------------------------------------------------------------------
def _scipy(system, gtol, maxiter, method, fraction, callback):
    """scipy.optimize.minimize on coordinates x relative to the start pose (3D rotations as
    rotation vectors from the start orientation, gradient exact through the SO(3) Jacobian, the
    Hessian exact at x_rot = 0 and transformed by it elsewhere)."""
    c0, r0 = system.centres.copy(), system.rotations.copy()
    d = system.dim
    keep = system.dof_ak >= 0
    L = system.length
    state = {"anchor": np.zeros(system.ndof), "cache": None}

    def pose(x):
        full = np.zeros(system.dof_ak.shape)
        full[keep] = x[system.dof_ak[keep]]
        rot = full[:, d:] / L
        return c0 + full[:, :d], rotation_matrices(rot[:, 0] if d == 2 else rot, d) @ r0, rot

    def jac_rot(rot):
        """(A, 3, 3) J_l(φ) for 3D; None in 2D (θ is additive)."""
        return None if d == 2 else left_jacobian(rot)

    def evaluate(x, hessian=False):
        c = state["cache"]
        if c is not None and np.array_equal(c[0], x) and (c[4] is not None or not hessian):
            return c
        centres, rotations, rot = pose(x)
        system.centres, system.rotations = centres, rotations  # for the safety bound
        try:
            e, f, hess = system.evaluate(centres, rotations, hessian=hessian)
        except OverlapError:
            e, f, hess = np.inf, None, None
        state["cache"] = (x.copy(), e, f, rot, hess if hessian else None)
        return state["cache"]

    def safe(x):
        """Whether the straight step from the last accepted point to x is safe."""
        ca, ra, _ = pose(state["anchor"])
        cx, rx, _ = pose(x)
        system.centres, system.rotations = ca, ra
        q = system.step_between(ca, ra, cx, rx)
        alpha, _ = system.step_bound(q, fraction)
        return alpha >= 1.0

    def fun(x):
        if not safe(x):
            return np.inf
        return evaluate(x)[1]

    def grad_at(x, rotations, forces, rot):
        g = system.gradient(forces, system.arms(rotations))
        if d == 3:
            jl = jac_rot(rot)
            full = np.zeros(system.dof_ak.shape)
            full[keep] = g[system.dof_ak[keep]]
            full[:, 3:] = np.einsum("aji,aj->ai", jl, full[:, 3:])
            g = full[keep]
        return g

    def jac(x):
        xx, e, f, rot, _ = evaluate(x)
        if f is None:
            return np.full(system.ndof, np.nan)
        return grad_at(x, pose(x)[1], f, rot)

    def hess(x):
        xx, e, f, rot, h = evaluate(x, hessian=True)
        if f is None:  # scipy builds the model at rejected trial points too: any H will do
            return np.eye(system.ndof) if method == "trust-exact" else \
                scipy.sparse.identity(system.ndof, format="csr")
        rotations = pose(x)[1]
        dense = method == "trust-exact"
        hq = system.hessian(h, f, system.arms(rotations), dense=dense)
        if d == 3:
            jl = jac_rot(rot)
            t = scipy.sparse.lil_matrix(scipy.sparse.eye(system.ndof))
            for a in range(system.dof_ak.shape[0]):
                idx = system.dof_ak[a, 3:]
                if (idx >= 0).all():
                    t[np.ix_(idx, idx)] = jl[a]
            t = t.tocsr()
            hq = t.T @ (hq @ t) if dense else (t.T @ (hq @ t)).tocsr()
            hq = np.asarray(hq) if dense else hq
        return hq

    res = MinimiseResult(False, "step limit", "", np.nan, np.nan, 0, 0, 0, method, gtol, 0.0)

    def cb(intermediate_result):
        x = intermediate_result.x
        state["anchor"] = np.array(x, dtype=float)
        res.nit += 1
        _, e, f, rot, _ = evaluate(state["anchor"])
        g = jac(state["anchor"])
        res.history.append((e, float(np.linalg.norm(g))))
        if callback is not None:
            system.centres, system.rotations = pose(state["anchor"])[:2]
            callback(system, res)
        if np.linalg.norm(g) <= gtol:
            raise StopIteration

    hcache = {}

    def hessp(x, p):
        if "x" not in hcache or not np.array_equal(hcache["x"], x):
            hcache["x"], hcache["h"] = x.copy(), hess(x)
        return hcache["h"] @ p

    x0 = np.zeros(system.ndof)
    fun(x0)
    kwargs = {"jac": jac, "callback": cb, "method": method,
              "options": {"maxiter": maxiter, "gtol": gtol}}
    if method == "trust-exact":
        kwargs["hess"] = hess
    else:
        kwargs["hessp"] = hessp
    out = scipy.optimize.minimize(fun, x0, **kwargs)
    x = state["anchor"] if len(res.history) else x0
    if out.success or out.status == 1 or np.isfinite(out.fun):
        xe = np.asarray(out.x, dtype=float)
        if np.isfinite(fun(xe)) and evaluate(xe)[1] <= evaluate(x)[1]:
            x = xe
    centres, rotations, rot = pose(x)
    system.centres, system.rotations = centres, rotations
    e, f, _ = system.evaluate(centres, rotations)
    gnorm = float(np.linalg.norm(system.gradient(f, system.arms())))
    res.energy = e
    if not _finished(res, gnorm, gtol, maxiter):
        res.status = "no progress"
        res.message = f"no progress: scipy stopped ({out.message}), ‖g‖ = {gnorm:.3g} eV/Å"
    res.min_gap = system.smallest_gap()
    return res
