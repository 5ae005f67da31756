"""Quasi-static equilibrium of rigid aggregates: energy minimisation over rigid-body coordinates,
stopped only at a verified local minimum.

Coordinates and gradient: per aggregate the centre (Å) and the rotation scaled by a length L
(default the particle radius R), so g = (−F_a, −τ_a / L) is in eV/Å and ‖g‖₂ is taken over the
whole system.  ``converged`` means a verified minimum (:mod:`.equilibrium`): ‖g‖₂ ≤ gtol *and*
no negative curvature beyond −``curvature_tol`` apart from the exact zero modes.  A state with a
small gradient at a saddle or on a plateau is left along its negative curvature.

The paper's gtol (0.01, no unit) read as eV/nm is our 1e-3 eV/Å.  The default gtol,
:data:`DEFAULT_GTOL`, is the tolerance at which k̄ and log10 ρ̄ agree with the verified minimum
of the same start on every start of ``benchmarks/bench_equilibrium.py`` (see
``docs/minimiser.md``); a looser gtol stops early on the flat tail of the potential.

Methods (``method=``):

* ``"newton"`` (``"auto"`` picks it up to :data:`~.equilibrium.DENSE_LIMIT` coordinates):
  trust-region Newton on the analytic reduced Hessian, with curved steps
  (:mod:`.contacts`): each aggregate turns about its contacts, the end point is projected so
  that every contact keeps its linearly predicted length, and the model carries the matching
  curvature term — so steps along rolling and sliding modes are hundreds of Å long instead of
  a few.  The step bound (:meth:`RigidSystem.step_bound`) lets an approaching pair close onto
  the well in one step and guarantees that no pair overlaps or passes through another along
  the whole path; where it would cut the step at an approaching pair, the step lands that pair
  (and the next ones it meets, up to :data:`LANDINGS`) on the well instead and goes on
  (:meth:`NewtonTrustRegion._land`).  The subproblem is solved by Cholesky factorisations
  (Moré–Sorensen).
* ``"lbfgs"``: limited-memory BFGS with a backtracking (Armijo) line search whose first trial
  is capped by the step bound; no Hessian while it runs (the minimum test at the end uses one).
* ``"trust-exact"``, ``"trust-krylov"``, ``"trust-ncg"``: scipy's trust-region methods on the
  same coordinates (the Krylov and Newton-CG ones on the sparse Hessian), with the step bound
  applied as a barrier: an unsafe trial point has infinite energy, so it is rejected.

The gradient methods (lbfgs, scipy) end with the same test: when they reach gtol, Newton takes
over to verify (and to leave a saddle), or, beyond the dense limit, the sparse test decides
and a negative-curvature step restarts the method.
"""
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.optimize
import scipy.sparse
import scipy.sparse.linalg
from threadpoolctl import ThreadpoolController

from ..errors import OverlapError, plain
from .bodies import left_jacobian, rotation_matrices
from .contacts import Contacts
from .equilibrium import (CURVATURE_TOL, DENSE_LIMIT, hessian_uncertainty, lifted, lowest_mode,
                          newton_step, sparse_definite_factor)
from .linalg import cholesky_solve
from .system import RigidSystem

_CONTROLLER = []

#: Default gtol of :func:`minimise`, eV/Å (see the module docstring).
DEFAULT_GTOL = 1e-5
#: Default fraction of its gap a pair below the well may close in one step (see
#: :meth:`RigidSystem.step_bound`; pairs farther out may close onto the well).
DEFAULT_FRACTION = 0.1
#: Default initial trust radius of the Newton method, Å.
TRUST_RADIUS = 10.0
#: Coordinates from which the Newton method may use sparse linear algebra, and the largest
#: fraction of the reduced Hessian's entries that may be non-zero for it (2D, 10⁴ particles,
#: 3 000 coordinates: 0.7 %, a sparse factorisation 15 ms against 210 ms dense; 3D at 10 %,
#: 1 200 coordinates: 10 %, 43 ms against 13 ms).
SPARSE_NEWTON = 2000
SPARSE_DENSITY = 0.03
#: Relative tolerance of ‖p‖ = Δ in the trust-region subproblem of the Newton method (the
#: Moré–Sorensen iteration needs one factorisation per refinement; 1e-3 until stop 21 took
#: ~9 dense factorisations a step on 1 200 coordinates, 0.1 with :data:`MU_LADDER` 7.5).
SUBPROBLEM_RTOL = 0.1
#: Approaching pairs a Newton step may land on the van der Waals well at most
#: (:meth:`NewtonTrustRegion._land`); 0: the step stops where the first one lands.
LANDINGS = 64
#: A landing step at least this fraction of the trust radius long may grow the radius like a
#: boundary step (default inf: never; see docs/minimiser.md for 0.25, measured, not adopted).
LANDING_GROWTH = np.inf
#: Whether a contact in the well's outer part (gap between well/(1 − fraction) and the contact
#: gap) that limits a step settles onto the well's minimum in it, as approaching pairs land,
#: instead of cutting the step (20 ramp steps at 30 %: 1 500 → 1 128 trial steps).
SETTLE_CONTACTS = True
#: Whether a projected contact in the well's inner part (gap ≤ landing/(1 − fraction), 2.14 Å:
#: within one budget of the minimum) that limits a step closes by exactly its budget
#: (fraction·gap, linearly) while the rest of the step is re-solved, as landing pairs are,
#: instead of cutting the whole step at α < 1 (stop 29: one such contact anywhere cut every
#: step of a large scene; 3D 200 × 50 at 10 %, eight seeds: 4 401 → 3 839 iterations; the
#: 5 × 5 strain step 838 → 612; docs/minimiser.md)
BUDGET_CONTACTS = True
#: Factorisations a landing step may spend lowering the subproblem's μ (NewtonTrustRegion._land)
LANDING_RESOLVES = 4
#: A landed pair that limits a step to α ≥ 1 − LANDED_ROUNDING does so by rounding (its linear
#: distance sits on the well, its path is not linear): μ is lowered all the same, and a step
#: on the radius at such an α counts as a boundary step (large scenes only).  Before
#: (stop 23) three landing steps in five ended there, so μ was lowered in one in four (3D
#: 200 × 50 at 10 %, eight seeds: 7 006 → 6 114 iterations, 1 381 → 1 324 s; docs/minimiser.md).
LANDED_ROUNDING = 1e-6
#: Whether a lowered μ whose step a landed pair's path cuts backs up (bisection on μ) rather
#: than ending the landing (stop 23)
LANDED_BACKUP = True
#: After a rejected step of length L the radius regrows to RADIUS_MEMORY·L at most; each step
#: accepted at that cap relaxes L by RADIUS_RELAX (np.inf: the plain doubling)
RADIUS_MEMORY, RADIUS_RELAX = 0.7, 1.25
#: Coordinates from which a scene is large: its landed steps lower μ (LANDING_RESOLVES), its
#: radius remembers rejections (RADIUS_MEMORY) and its dense subproblem factorises in single
#: precision (SINGLE_PRECISION).  Below (the paper's scenes: 150 coordinates in 2D, 300 in
#: 3D) they do not pay: on System 1's 8 starts 7 % fewer iterations but 34 % more time
#: (benchmarks/bench_newton_variants.py, variant large-everywhere).
LARGE_SCENE = 600
SINGLE_PRECISION = True
#: The penalty on the landed pairs' distances in those factorisations, × the subproblem's μ
LANDING_PENALTY = 10.0
#: Off (0) by default: a large dense scene's trust region scaled per aggregate, ‖D p‖ ≤ Δ, D²
#: the mean |diagonal| of each aggregate's block of the model over the median aggregate's,
#: clipped to [SCALED_TRUST⁻², SCALED_TRUST²].  At 10, on the 3D 200 × 50 scene's eight seeds:
#: 15 % fewer iterations but ~20 % more per iteration, no faster (docs/minimiser.md).
SCALED_TRUST = 0.0
#: While ‖g‖ (eV/Å) exceeds this, a large scene's model drops the negative radial curvature
#: of the pairs that are not contacts: the approach model (0: never; docs/minimiser.md).  On
#: the 3D 200 × 50 scene's eight seeds: 5 702 → 4 656 iterations, 1 241 → 871 s.
CONVEX_APPROACH = 1.0
#: The approach model (CONVEX_APPROACH) also leaves out the pairs whose |U'/r| and |U''| are
#: both at most this, eV/Å² (0: none): the cutoff's far field, ~190 000 of 194 000 pairs on the
#: 3D 200 × 50 scene, 2e-5 eV/Å² in ‖ΔH‖₂ (1e-6: 5e-4, and more iterations).  The end game's
#: model and the equilibrium test keep every pair (docs/minimiser.md).
MODEL_CURVATURE = 1e-8
#: Negative-curvature steps (saddle escapes) of one minimisation at most.
MAX_ESCAPES = 200
#: Newton steps that try to resolve a negative curvature within the Hessian's uncertainty
#: before it is followed as a real one.
POLISH_LIMIT = 30


def _full(alpha):
    """Whether a step cut to ``alpha`` is a full one but for rounding (LANDED_ROUNDING)."""
    return alpha >= 1.0 - LANDED_ROUNDING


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

    ``status`` is ``"converged"`` (a verified minimum: ``converged`` and ``verified`` True),
    ``"step limit"`` or ``"no progress"``.  ``min_eigenvalue`` is the smallest eigenvalue of the
    reduced Hessian (outside the exact zero modes) checked at the returned state, eV/Å² (NaN
    when ‖g‖ never reached gtol there); ``escapes`` counts the steps taken along negative
    curvature from states with ‖g‖ ≤ gtol.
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
    history: list = field(default_factory=list)  #: (energy, ‖g‖, α, radius) per accepted step
    min_eigenvalue: float = np.nan  #: eV/Å², see above
    verified: bool = False  #: the returned state passed the minimum test
    escapes: int = 0        #: negative-curvature steps
    curvature_tol: float = CURVATURE_TOL  #: eV/Å²

    def __str__(self):
        lam = "" if not np.isfinite(self.min_eigenvalue) else \
            f", λ_min = {self.min_eigenvalue:.3g} eV/Å²"
        return (f"{self.method}: {self.status} after {self.nit} iterations ({self.nfev} "
                f"evaluations, {self.nhev} Hessians, {self.wall_time:.3g} s): ‖g‖ = "
                f"{self.gradient_norm:.3g} eV/Å (gtol {self.gtol:g}){lam}, "
                f"E = {self.energy:.10g} eV")


def minimise(atoms, gtol=DEFAULT_GTOL, method="auto", maxiter=10000, *, length=None,
             fraction=DEFAULT_FRACTION, callback=None, trust_radius=TRUST_RADIUS,
             max_trust_radius=1e4, curvature_tol=CURVATURE_TOL, trial_callback=None):
    """Minimise the energy of ``atoms`` over the rigid-body coordinates of its aggregates, to a
    verified local minimum.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.CompositeCalculator` (whose pair list bounds every
        step: no overlap, contacts followed), or any ASE calculator with forces and the
        property ``hessian`` (e.g. an ASE ``SumCalculator``; steps are then bounded by the trust
        radius only).  Aggregates from the attached :class:`~ase_vdwcomposite.RigidAggregates`
        or the tags.  Updated in place.
    gtol : float
        ‖g‖₂ ≤ gtol, eV/Å (torques divided by ``length``), is the first half of the test
        (default :data:`DEFAULT_GTOL`); the second is the curvature test.
    method : str
        One of :data:`METHODS` (default ``"auto"``: ``"newton"`` up to
        :data:`~.equilibrium.DENSE_LIMIT` coordinates, ``"lbfgs"`` beyond).
    maxiter : int
        Iteration limit (then ``status == "step limit"``).
    length : float, optional
        Rotation length scale L, Å (default: the particle radius).
    fraction : float
        A pair within the well may close by this fraction of its gap in one step, one farther
        out onto the well's minimum (0 < fraction < 1; default :data:`DEFAULT_FRACTION`).
    callback : callable, optional
        ``callback(system, result_so_far)`` after every accepted step.
    trust_radius, max_trust_radius : float
        Initial and largest trust radius of the Newton method, Å (default 10 Å and 1e4 Å).
        ``trust_radius=None``: the length of the Newton step when the start's model is
        positive definite (a start near a minimum, e.g. the previous step of a strain run
        held at constant strain: its first trial is the Newton step), else 10 Å.
    curvature_tol : float
        Negative-curvature tolerance of the minimum test, eV/Å² (default
        :data:`~.equilibrium.CURVATURE_TOL`).
    trial_callback : callable, optional
        ``trial_callback(newton)`` after every trial step of the Newton method, accepted or
        not, with the :class:`NewtonTrustRegion` (``newton.last_step`` says what limited the
        step; ``benchmarks/profile_newton.py``).

    Returns
    -------
    MinimiseResult

    Raises :class:`~ase_vdwcomposite.OverlapError` before any work when the start overlaps.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (np.isfinite(gtol) and gtol > 0):
        raise ValueError(f"gtol must be a positive gradient norm in eV/Å, got {plain(gtol)}")
    if not (0 < fraction < 1):
        raise ValueError(f"fraction must lie in (0, 1), got {plain(fraction)}")
    if int(maxiter) < 0:
        raise ValueError(f"maxiter must be >= 0, got {plain(maxiter)}")
    if not (np.isfinite(curvature_tol) and curvature_tol > 0):
        raise ValueError(f"curvature_tol must be a positive curvature in eV/Å², got "
                         f"{plain(curvature_tol)}")
    system = RigidSystem(atoms, length)
    maxiter = int(maxiter)
    t0 = time.perf_counter()
    if method == "auto":
        method = "newton" if system.ndof <= DENSE_LIMIT else "lbfgs"
        label = "auto"
    else:
        label = method
    # the dense algebra is small: BLAS threads only contend (7× slower eigh on 2 busy cores)
    with blas_single_thread():
        if method == "newton":
            res = _newton(system, gtol, maxiter, fraction, callback, trust_radius,
                          max_trust_radius, curvature_tol, trial_callback=trial_callback)
        else:
            res = _gradient_method(system, method, gtol, maxiter, fraction, callback,
                                   curvature_tol, trust_radius, max_trust_radius,
                                   trial_callback)
    res.method = label if label == method else f"{label} ({method})"
    system.write()
    res.wall_time = time.perf_counter() - t0
    res.nfev, res.nhev = system.nevaluations, system.nhessians
    res.min_gap = system.smallest_gap()
    res.curvature_tol = float(curvature_tol)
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


#: Multiples of the last step's multiplier tried when the model is indefinite: the first
#: definite one close above −λ₁ puts |p| ≥ Δ, where the secular Newton iteration converges
#: from below without failed factorisations.
MU_LADDER = np.array([1.0, 1.5, 2.25, 4.0, 16.0])
#: The warm start's multiplier (:meth:`NewtonTrustRegion._warm_mu`) goes down at most to this
#: fraction of the last one
CLIP_LO = 1e-4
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


def trust_region_step_cholesky(h, g, radius, rtol=1e-6, maxiter=50, shift=1e-10, info=None,
                               mu0=None, single=False, newton_first=False):
    """The trust-region subproblem of :func:`trust_region_step` by Cholesky factorisations
    (Moré–Sorensen): Newton on 1/‖p(μ)‖ − 1/Δ with p(μ) = −(H + μI)⁻¹g, safeguarded by a
    bracket.  An indefinite H costs one extreme eigenpair (for the bound μ > −λ₁ and the hard
    case) — unless ``mu0``, a multiplier that made H + μ₀I definite (the last one of a slowly
    changing model), starts the iteration: then a failed factorisation only raises the
    bracket's lower end.  Each factorisation costs ~20 µs for 150 coordinates, ``eigh`` 0.5–2 ms.

    Returns ``(p, predicted change, on_boundary)``, or None when the iteration fails (the
    caller then falls back to :func:`trust_region_step`).  ‖p‖ matches ``radius`` to ``rtol``.
    ``shift`` (relative to the largest diagonal entry) is added to H: a small one makes a
    periodic system's exact zero mode definite; 0 when the caller has lifted its zero modes
    (a shift also hides negative curvature smaller than itself).  ``info`` (a dict), if
    given, gets ``indefinite`` (whether H + shift was not positive definite; None when a warm
    start made the test needless: :func:`_warm_start`), ``mu``,
    ``solve`` (b ↦ (H + μI)⁻¹b with the last factorisation, or None) and ``factorise``
    ((μ, R, ρ) ↦ a solve of H + μI + ρRᵀR, or None where it is not definite).  ``single``:
    factorise in single precision (2× faster at n = 1 200) and refine each step once in
    double; a Newton step (μ = 0) whose residual stays above :data:`SINGLE_RESIDUAL` × ‖g‖ is
    redone in double, and so is a failed factorisation at μ = 0 unless ``mu0`` > 0.
    ``newton_first``: try μ = 0 before the warm start (:func:`_warm_start`).  The solves
    handed out are single-precision ones (the landings' KKT rows hold their
    constraints exactly whatever the solve's error).
    """
    n = len(h)
    scale = max(float(np.abs(np.diag(h)).max(initial=0.0)), 1e-300)
    diag = np.diag_indices(n)
    info = {} if info is None else info
    gnorm = float(np.linalg.norm(g))

    # Fortran order once: a transposing copy per factorisation cost a third of each (n = 1200)
    h_f = np.array(h, dtype=float, order="F")
    h_s = h_f.astype(np.float32, order="F") if single else h_f

    def cholesky(mu, extra=None, m=h_s):  # the factor of H + μI (+ extra), None if not definite
        a = m.copy(order="F")
        a[diag] += m.dtype.type(mu + shift * scale)
        if extra is not None:
            a += extra.astype(m.dtype)
        c, status = (_SPOTRF if m.dtype == np.float32 else _POTRF)(a, lower=1, clean=0,
                                                                     overwrite_a=1)
        return c if status == 0 else None

    def applier(c):  # b ↦ (H + μI)⁻¹b with a factor (single: ~1e-7 × cond relative error)
        return lambda b: cholesky_solve(c, b).astype(float, copy=False)

    def qnorm(c, p):  # ‖L⁻¹p‖
        trtrs = _STRTRS if c.dtype == np.float32 else _TRTRS
        return np.linalg.norm(trtrs(c, p.astype(c.dtype), lower=1)[0])

    def solve(mu):  # LAPACK directly: scipy.linalg's wrappers cost more than n = 150 work
        c = cholesky(mu)
        if c is None and single and mu == 0 and not (mu0 is not None and mu0 > 0):
            # single precision cannot tell an ill-conditioned definite H (a floppy mode beside
            # stiff contacts) from an indefinite one: near a minimum, ask double precision
            c = cholesky(mu, m=h_f)
        if c is None:
            return None, None
        apply = applier(c)
        p = -apply(g)
        if c.dtype == np.float32:  # one step of iterative refinement in double precision
            p -= apply(g + h_f @ p + (mu + shift * scale) * p)
            # (a boundary step need not solve its system exactly: the ratio test judges the
            # step it gets, its model value taken in double; the Newton step, μ = 0, must)
            if mu == 0 and not np.linalg.norm(g + h_f @ p + shift * scale * p) <= \
                    SINGLE_RESIDUAL * gnorm:  # too ill-conditioned for single precision
                c = cholesky(mu, m=h_f)
                if c is None:
                    return None, None
                p = -applier(c)(g)
        if np.isfinite(p).all():
            last[0] = c
            return c, p
        return None, None

    last = [None]

    def factorise(mu, rows=None, rho=0.0):  # a solve of H + μI + ρRᵀR, or None
        extra = None
        if rows is not None and rho:
            r = rows.astype(h_s.dtype)  # (the rank-k term in the factor's precision)
            extra = (h_s.dtype.type(rho) * r.T) @ r
        c = cholesky(mu, extra)
        return None if c is None else applier(c)

    info["factorise"] = factorise

    def done(p, boundary, mu):
        info["mu"] = mu
        f = last[0]
        info["solve"] = None if f is None else applier(f)
        return p, float(g @ p + 0.5 * p @ (h @ p)), boundary

    factor, p, mu, lo = _warm_start(solve, mu0, radius, MU_LADDER, last, done, info,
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
            return None
        pn = np.linalg.norm(p)
        if pn < radius:  # hard case: g (nearly) orthogonal to the lowest eigenvector
            # p + τv on the boundary; of the two roots, the one with the lower model value
            b, c = p @ v, pn**2 - radius**2
            disc = np.sqrt(b * b - c)
            cands = [p + (-b + disc) * v, p + (-b - disc) * v]
            return done(min(cands, key=lambda q: g @ q + 0.5 * q @ (h @ q)), True, mu)
    def again(*_):  # the hard case met from above, or no convergence: without the warm start
        return None if mu0 is None else trust_region_step_cholesky(h, g, radius, rtol, maxiter,
                                                                   shift, info, single=single)

    return _secular_newton(solve, qnorm,
                           factor, p, mu, lo, max(lo, mu) + gnorm / radius + 1e-300, radius,
                           rtol, maxiter, scale, done, again)


def _warm_start(solve, mu0, radius, ladder, last, done, info, newton_first=False):
    """The start of the Moré–Sorensen iteration shared by the dense and the sparse subproblem.

    Without a warm start (``mu0`` None or ≤ 0) it tries the Newton step, μ = 0.  With one it
    tries the multipliers ``mu0 × ladder`` first, from below, until H + μI is definite.  If
    that step reaches beyond Δ, μ* > μ > 0, and the Newton step cannot be the answer: it is
    not factorised.  (On the 3D target scene μ = 0 failed on nine steps in ten, an indefinite
    model, and a failed sparse one is a whole SuperLU factorisation.)  Otherwise μ = 0 is tried
    as well, and the iteration goes on from the warm start's factor, μ* ≤ μ.
    ``info["indefinite"]`` becomes whether H was found indefinite, None when not tested.
    ``last`` (a one-item list) holds the factor the solves hand out.  ``newton_first``: μ = 0
    first, and the warm start only when it is not definite (the order before stop 27).

    Returns ``(factor, p, mu, lo)``: a definite factor of H + μI and its step with ``lo`` ≤ μ*,
    or factor None when neither start is definite (``lo``: the highest μ that was not), or
    ``(done(...), None, 0, 0)`` for an interior Newton step."""
    lo = mu = 0.0
    factor = p = None
    warm = mu0 is not None and mu0 > 0
    if newton_first and warm:
        factor, p = solve(0.0)
        info["indefinite"] = factor is None
        if factor is not None:
            return (done(p, False, 0.0), None, 0.0, 0.0) if np.linalg.norm(p) <= radius \
                else (factor, p, 0.0, 0.0)
        return _first_definite(solve, float(mu0) * ladder)
    if warm:  # (H + μI not definite: neither is H, and μ* > μ)
        factor, p, mu, lo = _first_definite(solve, float(mu0) * ladder)
    info["indefinite"] = True if lo > 0 else None
    if warm and (factor is None or np.linalg.norm(p) > radius):
        return factor, p, mu, lo
    kept = (factor, p, mu, last[0])
    f0, p0 = solve(0.0)
    info["indefinite"] = f0 is None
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


def trust_region_step_sparse(h, g, radius, rtol=1e-3, maxiter=50, info=None, mu0=None,
                             newton_first=False):
    """:func:`trust_region_step_cholesky` for a sparse ``h`` (positive semi-definite or not,
    no exact zero modes: pin them first): Moré–Sorensen with sparse factorisations of
    H + μI, ‖L⁻¹p‖² = pᵀ(H + μI)⁻¹p taken from one more solve.  An indefinite H without a
    usable ``mu0`` is bracketed by raising μ (×4 from ‖g‖/Δ) until H + μI is definite; the
    hard case (and an iteration that does not converge) takes the lowest eigenvector
    (``eigsh``).  Returns ``(p, predicted change, on_boundary)`` or None when the iteration
    fails; ``info`` and ``newton_first`` as there."""
    h = scipy.sparse.csc_matrix(h)
    n = h.shape[0]
    eye = scipy.sparse.identity(n, format="csc")
    scale = max(float(np.abs(h.diagonal()).max(initial=0.0)), 1e-300)
    info = {} if info is None else info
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

    info["factorise"] = factorise

    def done(p, boundary, mu):
        info["mu"] = mu
        info["solve"] = None if last[0] is None else last[0].solve
        return p, float(g @ p + 0.5 * p @ (h @ p)), boundary

    lu, p, mu, lo = _warm_start(solve, mu0, radius, np.ones(1), last, done, info,
                                newton_first)
    if lu is not None and p is None:  # (the interior Newton step)
        return lu
    if lu is None:
        start = 4.0 * lo if lo > 0 else gnorm / radius + 1e-12 * scale
        lu, p, mu, lo = _first_definite(solve, start * 4.0 ** np.arange(40), lo)
        if lu is None:
            return None

    def hard(p, mu):  # the bracket collapsed at −λ₁: along the lowest eigenvector
        lam, v = scipy.sparse.linalg.eigsh(h, k=1, which="SA", tol=1e-10, maxiter=100 * n)
        v = v[:, 0]
        pn = np.linalg.norm(p)
        b, c = p @ v, pn**2 - radius**2
        if b * b - c < 0:
            return None
        disc = np.sqrt(b * b - c)
        cands = [p + (-b + disc) * v, p + (-b - disc) * v]
        return done(min(cands, key=lambda q: g @ q + 0.5 * q @ (h @ q)), True, mu)

    return _secular_newton(solve, lambda lu, p: np.sqrt(p @ lu.solve(p)), lu, p, mu, lo,
                           max(lo, mu) + gnorm / radius + 1e-300, radius, rtol, maxiter, scale,
                           done, hard, geometric=False)


def next_radius(radius, norm, rho, boundary, failed=np.inf, max_radius=np.inf, memory=None):
    """The trust radius after a trial step of length ``norm`` (Å) with ratio ``rho`` (actual
    over predicted change): ¼ of the step below ρ = ¼, twice the radius for a boundary step
    above ρ = ¾ — but, after a rejected step (ρ ≤ 1e-4) of length ``failed``, at most
    ``memory`` (default :data:`RADIUS_MEMORY`; ∞: plain doubling) of that length, which each
    step accepted at this cap relaxes by :data:`RADIUS_RELAX`.  (Without the memory, a floppy
    mode's radius cycled Δ, 2Δ, 4Δ rejected, Δ: a third of the steps on the 3D scene's
    settling were rejected.)
    Returns ``(radius, failed)``."""
    memory = RADIUS_MEMORY if memory is None else memory
    if rho < 0.25:
        return 0.25 * norm, (norm if rho <= 1e-4 else failed)
    if rho > 0.75 and boundary:
        grown = 2.0 * radius
        if np.isfinite(failed) and np.isfinite(memory):
            if radius >= 0.99 * memory * failed:
                failed *= RADIUS_RELAX
            grown = min(grown, max(radius, memory * failed))
        return min(grown, max_radius), failed
    return radius, failed


class NewtonTrustRegion:
    """Trust-region Newton iterations with curved steps on a :class:`RigidSystem` (see the
    module docstring).

    ``step()`` makes one trial step and returns whether it was accepted; ``gradient_norm``,
    ``energy`` and :meth:`lowest` describe the current (accepted) state.  ``curved=False``
    gives plain straight steps (no pivots, projection or curvature term); ``landing`` (Å)
    overrides the gap approaching pairs may close onto (default the well's; ``np.inf`` with
    ``fraction=0.5`` is the plain half-the-gap rule).  ``sparse``: the model as a sparse
    matrix and the subproblem by sparse factorisations (:func:`trust_region_step_sparse`, the
    translations pinned); None (default) chooses it from :data:`SPARSE_NEWTON` coordinates on
    when the reduced Hessian fills at most :data:`SPARSE_DENSITY` of its entries.
    ``landings``: approaching pairs a step may land on the well (default :data:`LANDINGS`;
    0 cuts the step where the first one lands).
    """

    def __init__(self, system, fraction=DEFAULT_FRACTION, radius=TRUST_RADIUS, max_radius=1e4,
                 curved=True, landing=None, sparse=None, landings=None):
        self.system, self.fraction = system, float(fraction)
        self.max_radius = float(max_radius)
        self.curved = bool(curved) and np.isfinite(system.well_gap)
        landings = LANDINGS if landings is None else landings
        if int(landings) != landings or landings < 0:
            raise ValueError(f"landings must be a whole number of pairs ≥ 0, got {landings!r}")
        self.landings = int(landings) if self.curved else 0
        self.landing = system.well_gap if landing is None else float(landing)
        self.zero = system.zero_modes()
        self.keep = system.pinned()
        self.energy, forces, hess = system.evaluate(hessian=True)
        if sparse is None:  # decided by the first Hessian's fill (_take)
            sparse = None if system.ndof >= SPARSE_NEWTON and self.keep is not None else False
        elif sparse and self.keep is None:
            raise ValueError("sparse Newton steps pin the translations: the cell must be "
                             "periodic in all its in-plane (2D) or all (3D) directions")
        self.sparse = sparse
        self.large = system.ndof >= LARGE_SCENE  # (see LARGE_SCENE)
        self._take(forces, hess)
        self.scale = self._scaling()  # the trust region's scale D of the next step
        self.radius = self._newton_norm() if radius is None else float(radius)
        self.rejections = 0
        self.failed = np.inf  # the last rejected step's length, Å
        self.alpha = 1.0
        self.mu = None  # the subproblem's last multiplier: the next one starts from it
        self._mu_solve = None  # and the solve of its factorisation (_warm_mu)

    def _take(self, forces, hess):
        s = self.system
        self.forces, self.hess = forces, hess
        self.contacts = None
        if self.curved:
            self.contacts = Contacts(s, s.centres, s.rotations, s.contact_gap)
            s.set_pivots(np.concatenate([self.contacts.i_c, self.contacts.j_c]))
        arms = s.arms()
        self.g = s.gradient(forces, arms)
        self.gradient_norm = float(np.linalg.norm(self.g))
        convex = s.contact_gap if self.large and CONVEX_APPROACH and self.curved and \
            self.gradient_norm > CONVEX_APPROACH else None
        drop = MODEL_CURVATURE if convex is not None and MODEL_CURVATURE > 0 else None
        self.h = s.hessian(hess, forces, arms, dense=self.sparse is False, convex_gap=convex,
                           drop=drop)
        if self.sparse is None:
            self.sparse = self.h.nnz <= SPARSE_DENSITY * s.ndof**2
            if not self.sparse:
                self.h = s.hessian(hess, forces, arms, convex_gap=convex, drop=drop)
        self.sparse = bool(self.sparse)
        self.model = self.h
        if self.contacts is not None and len(self.contacts):
            # the model of the projected path: H − Σ w_c ∇²r_c (contacts.py)
            w = self.contacts.forces(self.g)
            self.model = self.h + self.contacts.curvature(-w) if self.sparse else \
                self.contacts.curvature(-w, out=self.h.copy())
        self._lowest = None

    def _newton_norm(self):
        """‖D × Newton step‖ (Å; D the trust region's scale, :meth:`_scaling`) when the model
        is positive definite — a start near a minimum, whose first trial is then the Newton
        step — else :data:`TRUST_RADIUS`."""
        if self.sparse:
            keep = self.keep
            lu = sparse_definite_factor(self.model.tocsr()[keep][:, keep].tocsc())
            if lu is None:
                return TRUST_RADIUS
            norm = float(np.linalg.norm(lu.solve(self.g[keep])))
            return min(max(norm * (1.0 + 1e-9), 1e-3), self.max_radius) if np.isfinite(norm) \
                else TRUST_RADIUS
        try:
            norm = self._norm(newton_step(self.model, self.g, self.zero))
        except np.linalg.LinAlgError:
            return TRUST_RADIUS
        return min(max(norm * (1.0 + 1e-9), 1e-3), self.max_radius) if np.isfinite(norm) \
            else TRUST_RADIUS

    @property
    def stuck(self):
        return self.radius < 1e-10 or self.rejections > 60

    def lowest(self, curvature_tol=CURVATURE_TOL):
        """Lowest eigenpair (λ eV/Å², v) of the reduced Hessian in centroid coordinates at the
        current state, outside the exact zero modes (cached per state)."""
        if self._lowest is None:
            s = self.system
            pivots, s.pivots = s.pivots, np.zeros_like(s.pivots)
            h = s.hessian(self.hess, self.forces, s.arms(),
                          dense=s.ndof <= DENSE_LIMIT and not self.sparse)
            s.pivots = pivots
            self._lowest = lowest_mode(h, self.zero, curvature_tol, keep=s.pinned())
        return self._lowest

    def uncertainty(self):
        """How far the curvature test can trust the Hessian here, eV/Å²
        (:func:`~.equilibrium.hessian_uncertainty`)."""
        return hessian_uncertainty(self.gradient_norm, self.system.arms(), self.system.length)

    def _model_value(self, q):
        return float(self.g @ q + 0.5 * q @ (self.model @ q))

    def _scaling(self):
        """The trust region's scale D (ndof,) per aggregate (:data:`SCALED_TRUST`), or None."""
        if not (self.large and SCALED_TRUST > 0) or self.sparse:
            return None
        agg = self.system.dof_aggregate
        per = np.bincount(agg, np.abs(np.diag(self.model))) / np.bincount(agg)
        ref = float(np.median(per))
        if not ref > 0:
            return None
        c = float(SCALED_TRUST) ** 2
        return np.sqrt(np.clip(per / ref, 1.0 / c, c))[agg]

    def _norm(self, q):  # the trust region's norm ‖D q‖
        return float(np.linalg.norm(q if self.scale is None else self.scale * q))

    def _land(self, p, alpha, projected, solve, gz=None, mu=None, factorise=None):
        """Land approaching pairs on the well instead of cutting the whole step where the
        first one reaches it.  The pair that limits the step joins a landing set, and the step
        becomes the minimiser of the subproblem's model g·q + ½ qᵀ(M + μI)q (``solve`` applies
        its inverse, from the subproblem's last factorisation) with the linear distance of
        every pair in the set on the well — repeated while an approaching pair, or a contact
        in the well's outer part (:data:`SETTLE_CONTACTS`; it settles onto the minimum), or
        one in its inner part (:data:`BUDGET_CONTACTS`; its linear distance closes by its
        budget) limits the new step, up to :attr:`landings` pairs.  The landed pairs take
        away the directions the subproblem's μ was chosen for, so a landed step falls well
        inside the trust radius: while it does (in a large scene, :data:`LARGE_SCENE`), μ is
        lowered by Newton on 1/‖q(μ)‖ − 1/Δ of the constrained problem, up to
        :data:`LANDING_RESOLVES` times
        (``factorise(μ, R, ρ)`` → a solve of M + μI + ρRᵀR, or None where it is not
        definite; ``gz`` the gradient, ``mu`` the subproblem's μ).
        Returns the step (q, α, landed pair indices, pairs landed or settled, whether q is on
        the trust-region boundary) of lowest model value, the plain (p, α, [], 0, False) among
        them; the landed pairs (not the contacts) join the end point's projection."""
        s = self.system
        start = (s.centres, s.rotations)
        best = (p, alpha, [], 0, False, self._model_value(alpha * p), s.bound_limit)
        mask = np.zeros(s.pair_count(), dtype=np.bool_)
        sel, rows, rhs, cols, chosen = [], [], [], [], set()
        outer = self.landing / (1.0 - self.fraction)  # beyond: a pair's budget ends on the well
        first = max(projected, outer)
        target = s.contact_distance + self.landing
        keep = self.keep if self.sparse else None
        resolves = LANDING_RESOLVES if self.large and factorise is not None and mu is not None \
            and mu > 0 else 0
        lo, hi = 0.0, mu
        rho = 0.0 if mu is None else LANDING_PENALTY * mu  # eV/Å² per Å² of landed distance

        def apply(f, b):
            if keep is None:
                return f(b)
            y = np.zeros_like(b)
            y[keep] = f(b[keep])
            return y

        def onto_rows(v, miss):
            """v − Y λ with R Y λ = ``miss`` (Y = (M + μI)⁻¹Rᵀ, the columns ``cols``)."""
            y = np.array(cols).T
            jy = np.array(rows) @ y
            return v - y @ np.linalg.solve(0.5 * (jy + jy.T), miss)

        def constrained(p):
            """q = p − Y λ with every landing row's linear distance on the well."""
            return onto_rows(p, np.array([row @ p - d - tiny for row, (d, tiny) in
                                          zip(rows, rhs)]))

        q, a, over, cut, lowered = p, alpha, False, False, False
        end = ""  # why the landing ended (for profiles: last_step["landing_end"])
        while True:
            if a >= 1.0 or over or cut:  # free: move μ while the step misses the radius
                qn = self._norm(q)
                if not sel or resolves <= 0:
                    end = "resolves spent" if sel else "free"
                    break
                if cut:  # the lowered μ's step is cut by a landed pair's path: back up
                    lo = mu
                elif qn < (1.0 - SUBPROBLEM_RTOL) * self.radius and mu > 0:
                    hi = mu
                elif qn > (1.0 + SUBPROBLEM_RTOL) * self.radius:
                    lo = mu
                else:
                    end = "on the radius"
                    break
                dq = q if self.scale is None else self.scale**2 * q
                y = apply(solve, dq)
                y = onto_rows(y, np.array(rows) @ y)  # −dq/dμ of the constrained step
                qy = float(dq @ y)
                trial = mu - (1.0 / qn - 1.0 / self.radius) * qn**3 / qy if qy > 0 else lo
                trial = trial if lo < trial < hi and not cut else 0.5 * (lo + hi)
                cut = False
                f = None
                rmat = np.array(rows)
                rk = rmat if keep is None else rmat[:, keep]
                while resolves > 0 and f is None:
                    resolves -= 1
                    f = factorise(trial, rk, rho)
                    if f is None:
                        lo, trial = trial, 0.5 * (trial + hi)
                if f is None:
                    end = "not definite"
                    break
                mu, solve, lowered = trial, f, True
                # (the penalty ρ‖Rq − r‖² vanishes on the constraints: the same constrained
                # minimiser, with M + μI + ρRᵀR definite where only the landed directions were not)
                p = -apply(solve, gz - rho * (rmat.T @ np.array([d + t for d, t in rhs])))
                cols = list(apply(solve, rmat.T).T)  # (all rows in one solve)
                try:
                    q = constrained(p)
                except np.linalg.LinAlgError:
                    end = "singular"
                    break
                over = self._norm(q) > (1.0 + SUBPROBLEM_RTOL) * self.radius
                if over:
                    continue  # (beyond the radius: not a candidate)
                a, _ = s.step_bound(q, self.fraction, self.landing, projected, landed=mask)
                m = self._model_value(a * q)
                if m < best[5]:
                    on = _full(a) and self._norm(q) >= (1.0 - SUBPROBLEM_RTOL) * self.radius
                    best = (q, a, list(sel), len(chosen), bool(on), m, s.bound_limit)
                continue
            if len(chosen) >= self.landings:
                end = "landings"
                break
            lim = s.bound_limit
            if resolves > 0 and lim in chosen:  # a landed pair limits the step
                if _full(a):
                    a = 1.0  # (by rounding: the candidate keeps its α)
                    continue
                if lowered and LANDED_BACKUP:  # by its path's curvature, after a lowered μ
                    cut = True
                    continue
            if lim < 0 or lim in chosen:
                end = "landed pair" if lim >= 0 else "reach"
                break
            pair = Contacts(s, *start, 0.0, sel=np.array([lim]))
            r0, jc, jv = pair.rows(*start)
            gap = r0[0] - s.contact_distance
            # a contact in the well's outer part, projected already, settles onto the well's
            # minimum (holding or settling one in the inner part took more steps on strain
            # ramps); one there closes by its budget (BUDGET_CONTACTS)
            settle = SETTLE_CONTACTS and projected and outer < gap < projected
            if gap > first:  # an approaching pair: lands, and joins the projection
                mask[lim] = True
                sel.append(lim)
            elif not (settle or BUDGET_CONTACTS and 0.0 < gap < projected):
                end = "contact"
                break
            chosen.add(lim)
            row = pair.tdot(jc, jv, np.ones(1))
            if keep is not None:
                row[~keep] = 0.0
            rows.append(row)
            cols.append(apply(solve, row))
            if gap > first or settle:
                # a hair outside the well, so that rounding cannot cut the step at these pairs
                rhs.append((target - r0[0], 1e-9 * (r0[0] - target)))
            else:  # a contact closes by its budget, a hair less
                rhs.append((-self.fraction * gap, 1e-6 * self.fraction * gap))
            try:
                q = constrained(p)
            except np.linalg.LinAlgError:
                end = "singular"
                break
            a, _ = s.step_bound(q, self.fraction, self.landing, projected, landed=mask)
            m = self._model_value(a * q)
            if m < best[5]:
                best = (q, a, list(sel), len(chosen), False, m, s.bound_limit)
        s.bound_limit = best[6]  # (what limited the step taken, for profiles)
        self.landing_end = end
        return best[:5]

    def _project(self, p, pose, contacts=None):
        """End point of the curved step p (contacts back on their linear prediction, or as
        close as they get), or None when its correction is not provably safe."""
        s = self.system
        start = (s.centres, s.rotations)
        contacts = self.contacts if contacts is None else contacts
        centres, rotations, worst = contacts.project(start, p, pose)
        if not np.isfinite(worst):
            return None  # (a residual left by overconstrained contacts: the energy judges it)
        # the correction is a second leg of the path, from the straight end point: the plain
        # no-overlap rule along it (closing onto half the well's gap at most)
        pivots = s.pivots
        s.accept(*pose)
        s.pivots = np.zeros_like(pivots)
        dq = s.step_between(pose[0], pose[1], centres, rotations, pivots=False)
        alpha, _ = s.step_bound(dq, 0.5, 0.5 * self.landing)
        s.accept(*start)
        s.pivots = pivots
        return (centres, rotations) if alpha >= 1.0 else None

    def _warm_mu(self, g):
        """The next subproblem's warm start (``mu0``), from the last one's multiplier μ and
        factorisation: one secular Newton step on 1/‖p(μ)‖ − 1/Δ with the new gradient ``g``
        (in the subproblem's coordinates).  After a rejected step only Δ has changed, and
        the step lands within the subproblem's tolerance for Δ/4 … 2Δ where μ dominates the
        small eigenvalues (from below, ‖p‖ ≥ Δ, where μ = 0 need not be tried:
        :func:`_warm_start`); after an accepted one the model has moved, and a poor guess
        costs a factorisation or two.  The plain μ when there is nothing to start from."""
        mu, solve = self.mu, self._mu_solve
        if not mu or solve is None:
            return mu
        p = solve(g)
        pn, q2 = float(np.linalg.norm(p)), float(p @ solve(p))
        if not (q2 > 0 and np.isfinite(pn) and pn > 0):
            return mu
        radius = self.radius
        return float(np.clip(mu + pn**2 / q2 * (pn - radius) / radius, mu * CLIP_LO, 8.0 * mu))

    def _sparse_step(self, gz, info, newton_first=False):
        """The trust-region step with the translations pinned (sparse factorisations), or —
        should the iteration fail — a gradient step to the boundary.  Returns (p, boundary)."""
        keep = self.keep
        mu0 = self.mu if newton_first else self._warm_mu(gz[keep])
        sol = trust_region_step_sparse(self.model.tocsr()[keep][:, keep], gz[keep],
                                       self.radius, rtol=SUBPROBLEM_RTOL, info=info, mu0=mu0,
                                       newton_first=newton_first)
        self.mu, self._mu_solve = info.get("mu"), info.get("solve")
        p = np.zeros(self.system.ndof)
        if sol is None:
            p[keep] = -self.radius * gz[keep] / max(np.linalg.norm(gz[keep]), 1e-300)
            return p, True
        p[keep] = sol[0]
        return p, sol[2]

    def step(self, direction=None):
        """One trial step: the trust-region step of the model — which follows its negative
        curvature where it has some — or, when ``direction`` (a unit vector of negative
        curvature of the Hessian) is given and the model has none, a step of the trust radius
        along ±direction, downhill."""
        s, g = self.system, self.g
        z = self.zero
        info = {"indefinite": True}
        gz = g - z @ (z.T @ g)  # the zero modes carry no gradient but rounding
        self.scale = d = self._scaling()
        # μ = 0 first, and the plain last μ after it, for an escape along ``direction`` (it
        # asks whether the model is definite) and in a small scene (on the README's main job
        # the warm start measured no faster: 60–73 s against 55–63 s, alternating)
        newton_first = direction is not None or not self.large
        if self.sparse:
            p, boundary = self._sparse_step(gz, info, newton_first)
        else:
            hz = lifted(self.model, z)
            gs = gz
            if d is not None:  # the subproblem in the scaled coordinates D p
                hz = hz / d[:, None] / d[None, :]
                gs = gz / d
            mu0 = self.mu if newton_first else self._warm_mu(gs)
            sol = trust_region_step_cholesky(hz, gs, self.radius, rtol=SUBPROBLEM_RTOL, shift=0.0,
                                             info=info, mu0=mu0,
                                             single=self.large and SINGLE_PRECISION,
                                             newton_first=newton_first)
            self.mu, self._mu_solve = info.get("mu"), info.get("solve")
            if sol is None:  # the factorisations failed: the eigendecomposition always works
                lam, vecs = np.linalg.eigh(hz)
                sol = trust_region_step(lam, vecs, gs, self.radius)
            p, _, boundary = sol
            if d is not None:  # back: (M + μD²)⁻¹ for the solves the landing takes
                p = p / d
                solve, factorise = info.get("solve"), info.get("factorise")
                dc = d[:, None]

                def unscaled(f):  # b (ndof,) or (ndof, k) ↦ D⁻¹ f(D⁻¹ b)
                    return lambda b: f(b / d) / d if b.ndim == 1 else f(b / dc) / dc
                if solve is not None:
                    info["solve"] = unscaled(solve)
                if factorise is not None:
                    def scaled(mu, rows=None, rho=0.0, f=factorise):
                        c = f(mu, None if rows is None else rows / d[None, :], rho)
                        return None if c is None else unscaled(c)
                    info["factorise"] = scaled
        if direction is not None and not info["indefinite"]:
            length = self.radius if d is None else self.radius / self._norm(direction)
            p = (-1.0 if g @ direction > 0 else 1.0) * length * direction
            boundary = True
        else:
            direction = None
        projected = s.contact_gap if self.contacts is not None and len(self.contacts) else 0.0
        alpha, _ = s.step_bound(p, self.fraction, self.landing, projected)
        plain = (alpha * p if alpha < 1.0 else p, alpha)
        landed, nland = [], 0
        self.landing_end = ""
        if alpha < 1.0 and self.landings and direction is None and info.get("solve"):
            p, alpha, landed, nland, on = self._land(p, alpha, projected, info["solve"], gz,
                                                     self.mu, info.get("factorise"))
            # a landing step is shaped by its pairs: it counts as a boundary step (the
            # radius may grow) when its μ was lowered onto the radius, or when it still spans
            # a good part of the radius
            boundary = on or boundary and (not nland or self._norm(p) >=
                                           LANDING_GROWTH * self.radius)
        self.alpha = alpha
        if alpha < 1.0:
            p = alpha * p
            # (a large scene's step a hair short of α = 1 is a full one: LANDED_ROUNDING)
            boundary = boundary and self.large and _full(alpha)
        pred = float(g @ p + 0.5 * p @ (self.model @ p))
        #: What the last trial step was limited by (for profiles, benchmarks/profile_newton.py)
        limit_gap = np.nan
        if alpha < 1.0 and s.bound_limit >= 0:
            x = s.pair_vectors(sel=np.array([s.bound_limit]))[2]
            limit_gap = float(np.linalg.norm(x[0])) - s.contact_distance
        self.last_step = dict(radius=self.radius, norm=float(np.linalg.norm(p)), alpha=alpha,
                              limit=s.bound_limit, limit_gap=limit_gap, trust=bool(boundary),
                              escape=direction is not None,
                              indefinite=None if info["indefinite"] is None else
                              bool(info["indefinite"]), pred=pred, unsafe=False,
                              landed=nland, landing_end=self.landing_end)
        pose = s.moved(p)
        if nland:
            contacts = self.contacts
            if landed:
                # (the landed pairs are indices into the current neighbour list; the contacts
                # are kept as pairs: a rejected trial may have rebuilt the list since)
                land = Contacts(s, s.centres, s.rotations, 0.0, sel=np.array(landed))
                contacts = self.contacts.joined(land) if projected else land
            pose = self._project(p, pose, contacts)
            if pose is None:  # the landings' correction is not provably safe: the plain step
                p, self.alpha = plain
                pred = self._model_value(p)
                self.last_step.update(norm=float(np.linalg.norm(p)), alpha=self.alpha,
                                      pred=pred, landed=0)
                pose = s.moved(p)
                nland = 0
        if projected and not nland:
            pose = self._project(p, pose)
            self.last_step["unsafe"] = pose is None
        e_new = np.inf
        if pose is not None:
            try:
                e_new, f_new, hess_new = s.evaluate(*pose, hessian=True)
            except OverlapError:  # excluded by the step bound; a rejection if it happens
                e_new = np.inf
        actual = e_new - self.energy
        scale = 1e-13 * max(1.0, abs(self.energy))
        if abs(pred) < scale and np.isfinite(e_new):
            rho = 1.0 if actual <= scale else -1.0  # rounding level: judge by the sign only
        else:
            rho = actual / pred if pred < 0 else -1.0
        self.last_step.update(rho=rho, actual=actual, accepted=bool(rho > 1e-4 and
                                                                     np.isfinite(e_new)))
        self.radius, self.failed = next_radius(self.radius, self._norm(p), rho,
                                               boundary, self.failed, self.max_radius,
                                               RADIUS_MEMORY if self.large else np.inf)
        if rho > 1e-4 and np.isfinite(e_new):
            s.accept(*pose)
            self.energy = e_new
            self._take(f_new, hess_new)
            self.rejections = 0
            return True
        self.rejections += 1
        return False

    def run(self, gtol, maxiter, res=None, callback=None, curvature_tol=CURVATURE_TOL,
            trial_callback=None):
        """Iterate until a verified minimum (‖g‖ ≤ gtol, eV/Å, and no curvature below
        −``curvature_tol``, eV/Å²), ``maxiter`` iterations or no progress; the minimum test runs
        whenever ‖g‖ ≤ gtol.  Fills and returns a :class:`MinimiseResult` (``res`` to
        continue one); ``callback(system, res)`` after accepted steps, ``trial_callback(self)``
        after every trial step."""
        if res is None:
            res = MinimiseResult(False, "step limit", "", self.gradient_norm, self.energy, 0, 0,
                                 0, "newton", gtol, 0.0)
        polish = 0  # Newton steps in a row spent resolving an uncertain negative curvature
        while True:
            gnorm = self.gradient_norm
            res.energy, res.gradient_norm = self.energy, gnorm
            direction = None
            if gnorm <= gtol:
                lam, vec = self.lowest(curvature_tol)
                res.min_eigenvalue = lam
                if lam >= -curvature_tol:
                    _stop(res, "converged", f"verified minimum: ‖g‖ = {gnorm:.3g} ≤ gtol = "
                          f"{gtol:g} eV/Å, λ_min = {lam:.3g} ≥ −{curvature_tol:g} eV/Å²", True)
                    break
                polish += 1
                if lam < -curvature_tol - self.uncertainty() or polish > POLISH_LIMIT:
                    # (polishing that cannot shrink the uncertainty — a gradient at its rounding
                    # floor — must not hide a negative curvature: follow it)
                    polish = 0
                    if res.escapes >= MAX_ESCAPES:
                        _stop(res, "no progress", f"no progress: {res.escapes} negative-"
                              f"curvature steps, still λ_min = {lam:.3g} eV/Å² at ‖g‖ = "
                              f"{gnorm:.3g} eV/Å")
                        break
                    direction = vec  # a saddle or a plateau: leave it downhill
                # else: the curvature is within what a gradient this large leaves uncertain:
                # polish with a Newton step and test again
            if res.nit >= maxiter:
                _stop(res, "step limit", f"step limit: {maxiter} iterations, ‖g‖ = "
                      f"{gnorm:.3g} eV/Å")
                break
            if self.stuck:
                lam = res.min_eigenvalue if gnorm <= gtol else np.nan
                extra = f", λ_min = {lam:.3g} eV/Å² not resolved" if np.isfinite(lam) else ""
                _stop(res, "no progress", f"no progress: {self.rejections} rejected steps in a "
                      f"row, trust radius {self.radius:.3g} Å, ‖g‖ = {gnorm:.3g} eV/Å{extra}")
                break
            res.nit += 1
            accepted = self.step(direction)
            if trial_callback is not None:
                trial_callback(self)
            if accepted:
                res.escapes += direction is not None
                res.history.append((self.energy, self.gradient_norm, self.alpha, self.radius))
                if callback is not None:
                    callback(self.system, res)
        if not res.converged and self.gradient_norm > gtol:
            res.min_eigenvalue = np.nan
        return res


def _finished(res, gnorm, gtol, maxiter):
    """Record ‖g‖ and stop (True) when ‖g‖ ≤ gtol (the minimum test follows, see
    :func:`_gradient_method`) or at the iteration limit."""
    res.gradient_norm = gnorm
    if gnorm <= gtol:
        res.status = "gradient"
        res.message = f"‖g‖ = {gnorm:.3g} ≤ gtol = {gtol:g} eV/Å (minimum test pending)"
        return True
    if res.nit >= maxiter:
        res.status = "step limit"
        res.message = f"step limit: {maxiter} iterations, ‖g‖ = {gnorm:.3g} eV/Å"
        return True
    return False


def _stop(res, status, message, converged=False):
    res.status, res.message, res.converged = status, message, converged
    res.verified = converged
    return True


def _newton(system, gtol, maxiter, fraction, callback, radius, max_radius, curvature_tol,
            res=None, trial_callback=None):
    opt = NewtonTrustRegion(system, fraction, radius, max_radius)
    return opt.run(gtol, maxiter, res, callback, curvature_tol, trial_callback)


def _gradient_method(system, method, gtol, maxiter, fraction, callback, curvature_tol,
                     radius, max_radius, trial_callback=None):
    """A gradient method (lbfgs, scipy) to gtol, then the minimum test: Newton takes over up
    to the dense limit; beyond it the sparse test decides and a negative-curvature step
    restarts the method."""
    run = (lambda left: _lbfgs(system, gtol, left, fraction, callback)) if method == "lbfgs" \
        else (lambda left: _scipy(system, gtol, left, method, fraction, callback))
    res = run(maxiter)
    res.method = method
    while res.gradient_norm <= gtol and not res.verified:
        if system.ndof <= DENSE_LIMIT:
            return _newton(system, gtol, maxiter, fraction, callback, radius, max_radius,
                           curvature_tol, res, trial_callback)
        energy, forces, hess = system.evaluate(hessian=True)
        arms = system.arms()
        g = system.gradient(forces, arms)
        lam, vec = lowest_mode(system.hessian(hess, forces, arms, dense=False),
                               system.zero_modes(), curvature_tol, keep=system.pinned())
        res.min_eigenvalue = lam
        if lam >= -curvature_tol:
            _stop(res, "converged", f"verified minimum: ‖g‖ = {res.gradient_norm:.3g} ≤ gtol "
                  f"= {gtol:g} eV/Å, λ_min = {lam:.3g} eV/Å² (sparse test)", True)
            break
        if res.nit >= maxiter or res.escapes >= MAX_ESCAPES:
            _stop(res, "step limit" if res.nit >= maxiter else "no progress",
                  f"stopped at a saddle: ‖g‖ = {res.gradient_norm:.3g} eV/Å but λ_min = "
                  f"{lam:.3g} eV/Å²")
            break
        if not _escape(system, energy, g, vec, lam, radius, fraction):
            _stop(res, "no progress", f"no downhill step along the negative curvature "
                  f"λ_min = {lam:.3g} eV/Å²")
            break
        res.escapes += 1
        more = run(maxiter - res.nit)
        res.nit += more.nit
        res.history += more.history
        res.status, res.message = more.status, more.message
        res.gradient_norm, res.energy = more.gradient_norm, more.energy
    if not res.verified and res.status == "converged":
        res.status = "no progress"
    res.converged = res.verified
    return res


def _escape(system, energy, g, vec, lam, length, fraction):
    """Step along the negative-curvature direction ``vec`` (downhill sign): from ``length`` Å,
    doubled while the energy keeps falling (a plateau is wide) or halved until it falls; each
    trial within the step bound.  True when a step was taken."""
    d = (-1.0 if g @ vec > 0 else 1.0) * vec
    start = (system.centres, system.rotations)

    def trial(t):
        alpha, _ = system.step_bound(t * d, fraction, system.well_gap)
        pose = system.moved(alpha * t * d, *start)
        try:
            return system.evaluate(*pose)[0], pose, alpha
        except OverlapError:
            return np.inf, pose, alpha

    t = float(length)
    best = trial(t)
    if best[0] < energy:
        while best[2] >= 1.0 and t < 1e8:
            t *= 2.0
            nxt = trial(t)
            if not nxt[0] < best[0]:
                break
            best = nxt
    else:
        for _ in range(40):
            t *= 0.5
            best = trial(t)
            if best[0] < energy:
                break
    if best[0] < energy:
        system.accept(*best[1])
        return True
    return False


# --- L-BFGS ------------------------------------------------------------------------------------
def _lbfgs(system, gtol, maxiter, fraction, callback, memory=20, curvature=1.0, patience=None):
    """L-BFGS over rigid-body coordinates (re-based at every accepted point; s and y are in the
    world frame, so pairs stay consistent to first order).  ``curvature`` (eV/Å²) sets the
    first step −g / curvature.  Where the curvature along the steps is negative (the attractive
    tail) no pair is kept, and the steepest-descent step doubles in length while it is accepted
    whole.  With ``patience``, stops (no progress) when ‖g‖ has not reached a new low for that
    many iterations."""
    energy, forces, _ = system.evaluate()
    g = system.gradient(forces, system.arms())
    res = MinimiseResult(False, "step limit", "", float(np.linalg.norm(g)), energy, 0, 0, 0,
                         "lbfgs", gtol, 0.0)
    pairs = []
    fails = 0
    best, best_at = np.inf, 0
    reach = None  # length of the steepest-descent step without curvature information, Å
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
        if not pairs and reach is not None and np.linalg.norm(d) < reach:
            scale = reach / max(float(np.linalg.norm(d)), 1e-300)
            d, slope = d * scale, slope * scale
        alpha, _ = system.step_bound(d, fraction, system.well_gap)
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
            reach = None
        elif not pairs:
            reach = 2.0 * float(np.linalg.norm(s_)) if t >= min(1.0, alpha) else None
        energy, g = e_new, g_new
        res.history.append((energy, float(np.linalg.norm(g)), t, np.nan))
        if callback is not None:
            callback(system, res)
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
        if not np.isfinite(x).all():  # (a subproblem that overflowed)
            return False
        ca, ra, _ = pose(state["anchor"])
        cx, rx, _ = pose(x)
        system.centres, system.rotations = ca, ra
        q = system.step_between(ca, ra, cx, rx)
        alpha, _ = system.step_bound(q, fraction, system.well_gap)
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
    return res
