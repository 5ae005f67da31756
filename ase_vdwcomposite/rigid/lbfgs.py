"""L-BFGS over rigid-body coordinates, its first trial of every line search capped by the
step bound (no overlap along the path).  No Hessian while it runs; the minimum test at the end
(:mod:`.handover`) uses one."""
import numpy as np

from ..errors import OverlapError
from .result import HistoryRow, MinimiseResult


def lbfgs(system, gtol, maxiter, fraction, callback, memory=20, curvature=1.0, patience=None):
    """L-BFGS over rigid-body coordinates (re-based at every accepted point; s and y are in the
    world frame, so pairs stay consistent to first order).  ``curvature`` (eV/Å²) sets the
    first step −g / curvature.  Where the curvature along the steps is negative (the attractive
    tail) no pair is kept, and the steepest-descent step doubles in length while it is accepted
    whole.  With ``patience``, stops (no progress) when ‖g‖ has not reached a new low for that
    many iterations."""
    energy, forces, _ = system.evaluate()
    g = system.gradient(forces, system.arms())
    res = MinimiseResult.start("lbfgs", gtol, float(np.linalg.norm(g)), energy)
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
        if res.finished(gnorm, gtol, maxiter):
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
        res.history.append(HistoryRow(energy, float(np.linalg.norm(g)), t, np.nan))
        if callback is not None:
            callback(system, res)
    return res

