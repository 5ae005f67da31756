"""Trust-region Newton iterations with curved steps on a :class:`~..system.RigidSystem`.

One trial step (:meth:`NewtonTrustRegion.step`):

1. the subproblem (:mod:`.subproblem`) on the model (:mod:`.model`), dense or sparse;
2. the step bound (:meth:`RigidSystem.step_bound`): no pair overlaps or passes through
   another along the path; where it cuts the step, the step lands the pairs it meets
   (:mod:`.landing`);
3. the end point is projected so that every contact keeps its linearly predicted length
   (:meth:`~.contacts.Contacts.project`), and the projection's correction is checked safe;
4. the ratio of actual to predicted change accepts or rejects it and sets the next radius
   (:mod:`.radius`).

:meth:`NewtonTrustRegion.run` iterates to a verified minimum: whenever ‖g‖ ≤ gtol the lowest
eigenpair is tested; a negative curvature beyond the Hessian's uncertainty is left along its
eigenvector.
"""
from dataclasses import dataclass, replace

import numpy as np

from ...errors import OverlapError
from .contacts import Contacts
from ..equilibrium import hessian_uncertainty, lifted, lowest_mode
from ..result import HistoryRow, MinimiseResult
from .landing import Landing, full
from .model import build_model, newton_norm
from .options import TRUST_RADIUS, NewtonOptions
from .radius import next_radius
from .subproblem import (trust_region_step, trust_region_step_cholesky,
                         trust_region_step_sparse)

#: The warm start's multiplier (:meth:`NewtonTrustRegion._warm_mu`) falls at most to this
#: fraction of the last one.
CLIP_LO = 1e-4


@dataclass(frozen=True)
class TrialStep:
    """What one trial step did (``newton.last_step``, for observers and profiles): the trust
    ``radius`` and step ``norm`` (Å), the fraction ``alpha`` of the subproblem's step taken,
    the pair that ``limit``\\ed it (index into the neighbour list, −1: none) and its gap
    ``limit_gap`` (Å), whether it counted as a boundary step (``trust``), was an ``escape``
    along negative curvature, found the model ``indefinite`` (None: not tested), the
    ``pred``\\icted and ``actual`` change (eV), whether the projection was ``unsafe``, the
    pairs ``landed``, why the landing ended (``landing_end``), the ratio ``rho`` and whether
    it was ``accepted``.  ``path`` is the path to the end point as legs (pose_a, pose_b,
    pivots): each aggregate moves on a straight line of its pivot (offset from its centre,
    Å) and turns at a constant rate; a projected step has two legs, the step about the
    pivots of its start and the projection's correction about the centres.  Poses are
    (centres, rotations); ``path`` is empty when the end point was not safe."""
    radius: float
    norm: float
    alpha: float
    limit: int
    limit_gap: float
    trust: bool
    escape: bool
    indefinite: bool | None
    pred: float
    unsafe: bool
    landed: int
    landing_end: str
    rho: float
    actual: float
    accepted: bool
    path: tuple = ()


class NewtonTrustRegion:
    """Trust-region Newton iterations with curved steps (see the module docstring), set by
    ``options`` (:class:`.NewtonOptions`).

    ``step()`` makes one trial step and returns whether it was accepted; ``gradient_norm``,
    ``energy`` and :meth:`lowest` describe the current (accepted) state, ``last_step`` (a
    :class:`TrialStep`) the last trial.  Steps are straight where the system has no van der
    Waals well to keep contacts in (a calculator other than CompositeCalculator).
    """

    def __init__(self, system, options=None):
        opt = self.options = NewtonOptions() if options is None else options
        self.system, self.fraction = system, float(opt.fraction)
        self.max_radius = float(opt.max_trust_radius)
        self.curved = bool(np.isfinite(system.well_gap))
        self.landings = int(opt.landings) if self.curved else 0
        self.landing = system.well_gap
        self.zero = system.zero_modes()
        self._outer = None  # Z Zᵀ of the zero modes (_dense_step)
        self.keep = system.pinned()
        self.energy, forces, hess = system.evaluate(hessian=True)
        sparse = opt.sparse
        if sparse is None:  # decided by the first Hessian's fill (_take)
            sparse = None if system.ndof >= opt.sparse_newton and self.keep is not None \
                else False
        elif sparse and self.keep is None:
            raise ValueError("sparse Newton steps pin the translations: the cell must be "
                             "periodic in all its in-plane (2D) or all (3D) directions")
        self.sparse = sparse
        self.large = system.ndof >= opt.large_scene
        self._take(forces, hess)
        self.radius = float(opt.trust_radius) if opt.trust_radius is not None else \
            newton_norm(self.state, self.zero, self.keep, TRUST_RADIUS, self.max_radius)
        self.rejections = 0
        self.failed = np.inf  # the last rejected step's length, Å
        self.alpha = 1.0
        self.mu = None  # the subproblem's last multiplier: the next one starts from it
        self._mu_solve = None  # and the solve of its factorisation (_warm_mu)
        self.last_step = None

    def _take(self, forces, hess):
        self.state = build_model(self.system, forces, hess, self.options, curved=self.curved,
                                 large=self.large, sparse=self.sparse)
        self.sparse = self.state.sparse
        self._lowest = None

    @property
    def g(self):
        """The gradient at the current state (ndof,), eV/Å."""
        return self.state.g

    @property
    def gradient_norm(self):
        """‖g‖₂ at the current state, eV/Å."""
        return self.state.gradient_norm

    @property
    def model(self):
        """The model matrix at the current state (dense or CSR), eV/Å²."""
        return self.state.m

    @property
    def contacts(self):
        return self.state.contacts

    @property
    def stuck(self):
        return self.radius < 1e-10 or self.rejections > self.options.max_rejections

    def lowest(self, curvature_tol=None):
        """Lowest eigenpair (λ eV/Å², v) of the reduced Hessian in centroid coordinates at the
        current state, outside the exact zero modes (cached per state; ``curvature_tol``
        defaults to the options')."""
        if self._lowest is None:
            s, st = self.system, self.state
            tol = self.options.curvature_tol if curvature_tol is None else curvature_tol
            pivots, s.pivots = s.pivots, np.zeros_like(s.pivots)
            h = s.hessian(st.hess, st.forces, s.arms(),
                          dense=s.ndof <= self.options.dense_limit and not self.sparse)
            s.pivots = pivots
            self._lowest = lowest_mode(h, self.zero, tol, keep=s.pinned())
        return self._lowest

    def uncertainty(self):
        """How far the curvature test can trust the Hessian here, eV/Å²
        (:func:`~..equilibrium.hessian_uncertainty`)."""
        return hessian_uncertainty(self.gradient_norm, self.system.arms(), self.system.length)

    def model_value(self, q):
        """g·q + ½ qᵀMq, eV."""
        return float(self.g @ q + 0.5 * q @ (self.model @ q))

    @staticmethod
    def norm(q):
        """The trust region's norm, Å."""
        return float(np.linalg.norm(q))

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
        small eigenvalues (from below, ‖p‖ ≥ Δ, where μ = 0 need not be tried); after an
        accepted one the model has moved, and a poor guess costs a factorisation or two.  The
        plain μ when there is nothing to start from."""
        mu, solve = self.mu, self._mu_solve
        if not mu or solve is None:
            return mu
        p = solve(g)
        pn, q2 = float(np.linalg.norm(p)), float(p @ solve(p))
        if not (q2 > 0 and np.isfinite(pn) and pn > 0):
            return mu
        radius = self.radius
        return float(np.clip(mu + pn**2 / q2 * (pn - radius) / radius, mu * CLIP_LO, 8.0 * mu))

    def _sparse_step(self, gz, newton_first):
        """The trust-region :class:`.Solution` with the translations pinned (sparse
        factorisations), ``p`` of every coordinate; should the iteration fail, a gradient step
        to the boundary."""
        keep = self.keep
        mu0 = self.mu if newton_first else self._warm_mu(gz[keep])
        sol = trust_region_step_sparse(self.model.tocsr()[keep][:, keep], gz[keep],
                                       self.radius, rtol=self.options.subproblem_rtol,
                                       mu0=mu0, newton_first=newton_first)
        self.mu, self._mu_solve = sol.mu, sol.solve
        p = np.zeros(self.system.ndof)
        if sol.p is None:
            p[keep] = -self.radius * gz[keep] / max(np.linalg.norm(gz[keep]), 1e-300)
            return replace(sol, p=p, boundary=True)
        p[keep] = sol.p
        return replace(sol, p=p)

    def _dense_step(self, gz, newton_first):
        """The trust-region :class:`.Solution` by dense Cholesky factorisations, or — should
        they fail — from the eigendecomposition."""
        opt = self.options
        if self._outer is None:
            self._outer = self.zero @ self.zero.T
        hz = lifted(self.model, self.zero, self._outer)
        mu0 = self.mu if newton_first else self._warm_mu(gz)
        sol = trust_region_step_cholesky(hz, gz, self.radius, rtol=opt.subproblem_rtol,
                                         shift=0.0, mu0=mu0,
                                         single=self.large and opt.single_precision,
                                         newton_first=newton_first)
        self.mu, self._mu_solve = sol.mu, sol.solve
        if sol.p is None:  # the factorisations failed: the eigendecomposition always works
            lam, vecs = np.linalg.eigh(hz)
            eig = trust_region_step(lam, vecs, gz, self.radius)
            sol = replace(sol, p=eig.p, predicted=eig.predicted, boundary=eig.boundary)
        return sol

    def _trial(self, direction):
        """The subproblem's step, or a step of the trust radius along ±``direction`` (a unit
        vector of negative curvature) when the model has none there.  Returns (solution, p,
        boundary, gz, direction or None)."""
        g, z = self.g, self.zero
        gz = g - z @ (z.T @ g)  # the zero modes carry no gradient but rounding
        # μ = 0 first, and the plain last μ after it, for an escape along ``direction`` (it
        # asks whether the model is definite) and in a small scene (on the README's main job
        # the warm start measured no faster)
        newton_first = direction is not None or not self.large
        sol = self._sparse_step(gz, newton_first) if self.sparse else \
            self._dense_step(gz, newton_first)
        p, boundary = sol.p, sol.boundary
        if direction is not None and not sol.indefinite:
            p = (-1.0 if g @ direction > 0 else 1.0) * self.radius * direction
            boundary = True
        else:
            direction = None
        return sol, p, boundary, gz, direction

    def _end_point(self, p, plain, landed, nland, projected):
        """The pose the step ``p`` reaches (None: not provably safe), with the landed pairs
        and contacts projected.  Falls back to the ``plain`` step (p, α) when the landings'
        correction is not safe.  Returns (pose, p, nland, unsafe, path: :class:`TrialStep`)."""
        s = self.system
        start, pivots = (s.centres, s.rotations), np.array(s.pivots, dtype=float)
        pose = straight = s.moved(p)
        if nland:
            contacts = self.contacts
            if landed:
                # (the landed pairs are indices into the current neighbour list; the contacts
                # are kept as pairs: a rejected trial may have rebuilt the list since)
                land = Contacts(s, s.centres, s.rotations, 0.0, sel=np.array(landed),
                                options=self.options)
                contacts = self.contacts.joined(land) if projected else land
            pose = self._project(p, pose, contacts)
            if pose is None:  # the landings' correction is not provably safe: the plain step
                p, self.alpha = plain
                pose = straight = s.moved(p)
                nland = 0
        unsafe = False
        if projected and not nland:
            pose = self._project(p, pose)
            unsafe = pose is None
        if pose is None:
            path = ()
        elif nland or projected:
            path = ((start, straight, pivots), (straight, pose, np.zeros_like(pivots)))
        else:
            path = ((start, pose, pivots),)
        return pose, p, nland, unsafe, path

    def step(self, direction=None):
        """One trial step: the trust-region step of the model — which follows its negative
        curvature where it has some — or, when ``direction`` (a unit vector of negative
        curvature of the Hessian) is given and the model has none, a step of the trust radius
        along ±direction, downhill.  Returns whether it was accepted."""
        s = self.system
        sol, p, boundary, gz, direction = self._trial(direction)
        projected = s.contact_gap if self.contacts is not None and len(self.contacts) else 0.0
        alpha, _ = s.step_bound(p, self.fraction, self.landing, projected)
        plain = (alpha * p if alpha < 1.0 else p, alpha)
        landed, nland, end = [], 0, ""
        if alpha < 1.0 and self.landings and direction is None and sol.solve:
            out = Landing(self, p, alpha, projected, sol, gz).run()
            p, alpha, landed, nland, end = out.q, out.alpha, out.landed, out.count, out.end
            # a landing step is shaped by its pairs: it counts as a boundary step (the
            # radius may grow) when its μ was lowered onto the radius
            boundary = out.boundary or boundary and not nland
        self.alpha = alpha
        if alpha < 1.0:
            p = alpha * p
            # (a large scene's step a hair short of α = 1 is a full one)
            boundary = boundary and self.large and full(alpha)
        limit, limit_gap = s.bound_limit, np.nan
        if alpha < 1.0 and limit >= 0:
            x = s.pair_vectors(sel=np.array([limit]))[2]
            limit_gap = float(np.linalg.norm(x[0])) - s.contact_distance
        pose, p, nland, unsafe, path = self._end_point(p, plain, landed, nland, projected)
        pred = self.model_value(p)
        accepted, rho, actual, e_new, f_new, hess_new = self._judge(pose, pred)
        self.last_step = TrialStep(
            radius=self.radius, norm=float(np.linalg.norm(p)), alpha=self.alpha, limit=limit,
            limit_gap=limit_gap, trust=bool(boundary), escape=direction is not None,
            indefinite=None if sol.indefinite is None else bool(sol.indefinite), pred=pred,
            unsafe=unsafe, landed=nland, landing_end=end, rho=rho, actual=actual,
            accepted=accepted, path=path)
        opt = self.options
        self.radius, self.failed = next_radius(self.radius, self.norm(p), rho, boundary,
                                               self.failed, self.max_radius,
                                               opt.radius_memory if self.large else np.inf,
                                               opt.radius_relax)
        if accepted:
            s.accept(*pose)
            self.energy = e_new
            self._take(f_new, hess_new)
            self.rejections = 0
            return True
        self.rejections += 1
        return False

    def _judge(self, pose, pred):
        """Evaluate the end point: (accepted, ρ, actual change eV, energy, forces, Hessian)."""
        e_new, f_new, hess_new = np.inf, None, None
        if pose is not None:
            try:
                e_new, f_new, hess_new = self.system.evaluate(*pose, hessian=True)
            except OverlapError:  # excluded by the step bound; a rejection if it happens
                e_new = np.inf
        actual = e_new - self.energy
        scale = 1e-13 * max(1.0, abs(self.energy))
        if abs(pred) < scale and np.isfinite(e_new):
            rho = 1.0 if actual <= scale else -1.0  # rounding level: judge by the sign only
        else:
            rho = actual / pred if pred < 0 else -1.0
        accepted = bool(rho > 1e-4 and np.isfinite(e_new))
        return accepted, rho, actual, e_new, f_new, hess_new

    def run(self, gtol, maxiter, res=None, callback=None, trial_callback=None):
        """Iterate until a verified minimum (‖g‖ ≤ gtol, eV/Å, and no curvature below
        −``options.curvature_tol``), ``maxiter`` iterations or no progress; the minimum test
        runs whenever ‖g‖ ≤ gtol.  Fills and returns a :class:`MinimiseResult` (``res`` to
        continue one); ``callback(system, res)`` after accepted steps, ``trial_callback(self)``
        after every trial step."""
        if res is None:
            res = MinimiseResult.start("newton", gtol, self.gradient_norm, self.energy)
        self._polish = 0  # Newton steps in a row spent resolving an uncertain curvature
        while True:
            gnorm = self.gradient_norm
            res.energy, res.gradient_norm = self.energy, gnorm
            direction = None
            if gnorm <= gtol:
                done, direction = self._test(res, gtol)
                if done:
                    break
            if res.nit >= maxiter:
                res.stop("step limit", f"step limit: {maxiter} iterations, ‖g‖ = "
                         f"{gnorm:.3g} eV/Å")
                break
            if self.stuck:
                lam = res.min_eigenvalue if gnorm <= gtol else np.nan
                extra = f", λ_min = {lam:.3g} eV/Å² not resolved" if np.isfinite(lam) else ""
                res.stop("no progress", f"no progress: {self.rejections} rejected steps in a "
                         f"row, trust radius {self.radius:.3g} Å, ‖g‖ = {gnorm:.3g} eV/Å{extra}")
                break
            res.nit += 1
            accepted = self.step(direction)
            if trial_callback is not None:
                trial_callback(self)
            if accepted:
                res.escapes += direction is not None
                res.history.append(HistoryRow(self.energy, self.gradient_norm, self.alpha,
                                              self.radius))
                if callback is not None:
                    callback(self.system, res)
        if not res.converged and self.gradient_norm > gtol:
            res.min_eigenvalue = np.nan
        return res

    def _test(self, res, gtol):
        """The minimum test at ‖g‖ ≤ gtol: (stop, direction to leave along or None)."""
        tol = self.options.curvature_tol
        gnorm = self.gradient_norm
        lam, vec = self.lowest(tol)
        res.min_eigenvalue = lam
        if lam >= -tol:
            res.stop("converged", f"verified minimum: ‖g‖ = {gnorm:.3g} ≤ gtol = {gtol:g} "
                     f"eV/Å, λ_min = {lam:.3g} ≥ −{tol:g} eV/Å²", True)
            return True, None
        self._polish += 1
        if lam < -tol - self.uncertainty() or self._polish > self.options.polish_limit:
            # (polishing that cannot shrink the uncertainty — a gradient at its rounding
            # floor — must not hide a negative curvature: follow it)
            self._polish = 0
            if res.escapes >= self.options.max_escapes:
                res.stop("no progress", f"no progress: {res.escapes} negative-curvature "
                         f"steps, still λ_min = {lam:.3g} eV/Å² at ‖g‖ = {gnorm:.3g} eV/Å")
                return True, None
            return False, vec  # a saddle or a plateau: leave it downhill
        # else: the curvature is within what a gradient this large leaves uncertain: polish
        # with a Newton step and test again
        return False, None
