"""A gradient method (L-BFGS or scipy's) to gtol, then the minimum test.

Up to :attr:`.NewtonOptions.dense_limit` coordinates Newton takes over at gtol: it verifies the
minimum or leaves the saddle.  Beyond it the sparse test decides; at a saddle a step along the
negative curvature (:func:`escape`) restarts the gradient method.
"""
import numpy as np

from ..errors import OverlapError
from .equilibrium import lowest_mode
from .lbfgs import lbfgs
from .newton import NewtonTrustRegion
from .newton.options import TRUST_RADIUS
from .scipy_adapter import scipy_minimise


def gradient_then_test(system, method, gtol, maxiter, options, callback, trial_callback=None):
    """Run ``method`` ("lbfgs" or one of scipy's) on ``system`` to gtol (eV/Å), then the
    minimum test (see the module docstring).  Returns a :class:`~.result.MinimiseResult`."""
    fraction, tol = options.fraction, options.curvature_tol
    run = (lambda left: lbfgs(system, gtol, left, fraction, callback)) if method == "lbfgs" \
        else (lambda left: scipy_minimise(system, gtol, left, method, fraction, callback))
    res = run(maxiter)
    res.method = method
    while res.gradient_norm <= gtol and not res.verified:
        if system.ndof <= options.dense_limit:
            return NewtonTrustRegion(system, options).run(gtol, maxiter, res, callback,
                                                          trial_callback)
        energy, forces, hess = system.evaluate(hessian=True)
        arms = system.arms()
        g = system.gradient(forces, arms)
        lam, vec = lowest_mode(system.hessian(hess, forces, arms, dense=False),
                               system.zero_modes(), tol, keep=system.pinned())
        res.min_eigenvalue = lam
        if lam >= -tol:
            res.stop("converged", f"verified minimum: ‖g‖ = {res.gradient_norm:.3g} ≤ gtol "
                     f"= {gtol:g} eV/Å, λ_min = {lam:.3g} eV/Å² (sparse test)", True)
            break
        if res.nit >= maxiter or res.escapes >= options.max_escapes:
            res.stop("step limit" if res.nit >= maxiter else "no progress",
                     f"stopped at a saddle: ‖g‖ = {res.gradient_norm:.3g} eV/Å but λ_min = "
                     f"{lam:.3g} eV/Å²")
            break
        start = TRUST_RADIUS if options.trust_radius is None else options.trust_radius
        if not escape(system, energy, g, vec, start, fraction):
            res.stop("no progress", f"no downhill step along the negative curvature "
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


def escape(system, energy, g, vec, length, fraction):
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
