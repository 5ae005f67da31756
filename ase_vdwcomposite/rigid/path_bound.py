"""The step bound's kernels: how far a step may go before a pair of particles closes past its
budget anywhere along the step's curved path (:meth:`~.system.RigidSystem.step_bound`)."""
import numpy as np

from .._jit import jit


@jit
def path_alpha(b, a2, a3, budget, alpha):
    """Largest t ≤ alpha with t·b + t²·a2 + t³·a3 ≤ budget (coefficients ≥ 0, budget > 0).
    Newton from the right on this increasing convex cubic stays at or above the root; a
    relative 1e-9 below it is feasible unless rounding says otherwise (then bisection)."""
    if alpha * (b + alpha * (a2 + alpha * a3)) <= budget:
        return alpha
    t = alpha
    for _ in range(50):
        f = t * (b + t * (a2 + t * a3)) - budget
        df = b + t * (2.0 * a2 + 3.0 * t * a3)
        t_new = t - f / df
        if not t_new < t * (1.0 - 1e-13):
            break
        t = t_new
    lo, hi = 0.0, t
    t *= 1.0 - 1e-9
    if t * (b + t * (a2 + t * a3)) <= budget:
        return t
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid * (b + mid * (a2 + mid * a3)) <= budget:
            lo = mid
        else:
            hi = mid
    return lo


@jit
def pair_path_bound(w_nc, indptr, j_p, sid_p, shift_sc, v_nc, perp_nc, tang_nc, phi_n, contact,
                fraction, landing, projected, safe_fraction, far, landed_p):
    """Largest α ≤ 1 such that along the step α·q no listed pair closes more than its budget
    max(fraction·gap, gap − landing), and the smallest gap (Å).

    Particle n moves as u(t) = u₀ + t v + e(t), t ∈ [0, α], with v its linear velocity and
    e(t) = P (cos tφ − 1) + Q (sin tφ − tφ) the remainder of the exact rotation (φ the
    aggregate's rotation angle, P the arm's part perpendicular to the axis, Q = axis × arm;
    in 2D P is the arm).  As |r| ≥ r̂₀·r, a pair's gap along the path is at least
    gap₀ − t b − t² A₂ − t³ A₃ with b = max(0, −r̂₀·(v_j − v_i)), A₂ = Σ max(0, ±r̂₀·P)φ²/2
    (the centripetal part, counted only where it closes the pair) and
    A₃ = Σ |r̂₀·Q| φ³/6, using 1 − cos x ≤ x²/2 and |sin x − x| ≤ |x|³/6.  So no pair closes —
    or passes through another — beyond its budget anywhere on the path.  Pairs at a centre
    distance beyond ``far`` (whose budget exceeds what any two particles can close) are only
    measured.  Pairs flagged in ``landed_p`` (empty: none) are landing onto the well with a
    projected end point: their linear closing may reach gap − landing, their path has to keep
    safe_fraction·landing of gap.
    """
    n, d = w_nc.shape
    alpha = 1.0
    r2min = np.inf
    far2 = far * far
    limit = -1
    x = np.empty(d)
    nland = landed_p.shape[0]
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = j_p[p]
            r2 = 0.0
            for c in range(d):
                x[c] = w_nc[j, c] + shift_sc[sid_p[p], c] - w_nc[i, c]
                r2 += x[c] * x[c]
            r2min = min(r2min, r2)
            if r2 >= far2:
                continue
            r = np.sqrt(r2)
            gap = r - contact
            w = 0.0
            pj = 0.0
            pi = 0.0
            qj = 0.0
            qi = 0.0
            for c in range(d):
                w += x[c] * (v_nc[j, c] - v_nc[i, c])
                pj += x[c] * perp_nc[j, c]
                pi += x[c] * perp_nc[i, c]
                qj += x[c] * tang_nc[j, c]
                qi += x[c] * tang_nc[i, c]
            b = max(0.0, -w / r)
            a2 = 0.5 * (max(0.0, pj / r) * phi_n[j] ** 2 + max(0.0, -pi / r) * phi_n[i] ** 2)
            a3 = (abs(qj / r) * phi_n[j] ** 3 + abs(qi / r) * phi_n[i] ** 3) / 6.0
            budget = max(fraction * gap, gap - landing) if gap > landing else fraction * gap
            before = alpha
            if nland > 0 and landed_p[p]:
                if alpha * b > gap - landing:
                    alpha = (gap - landing) / b
                alpha = path_alpha(b, a2, a3, gap - safe_fraction * landing, alpha)
            elif budget <= 0.0:
                if b > 0.0 or a2 > 0.0 or a3 > 0.0:
                    alpha = 0.0
            elif gap < projected:
                # the endpoint is projected back onto the linear prediction: the budget bounds
                # the linear closing; along the path only no-overlap matters
                if alpha * b > budget:
                    alpha = budget / b
                alpha = path_alpha(b, a2, a3, safe_fraction * gap, alpha)
            else:
                alpha = path_alpha(b, a2, a3, budget, alpha)
            if alpha < before:
                limit = p
    return alpha, np.sqrt(r2min) - contact, limit


@jit
def particle_motion(dc, rot, arms_n, pivots, agg_n):
    """Per particle, for :func:`pair_path_bound`: the linear velocity v = δc + θ × arm, the
    lever's part P perpendicular to the rotation axis and Q = axis × lever (the lever is the
    arm from the pivot; 2D: P the lever, Q its quarter turn), the angle |θ| and the bound
    (θ²/2 + θ³/6)·|lever| of the rotation's remainder; and the largest move max |v| + that
    bound, Å (0 for none).  ``rot`` (A, 1) in 2D, (A, 3) in 3D."""
    n, d = arms_n.shape
    move = 0.0
    v = np.empty((n, d))
    perp = np.empty((n, d))
    tang = np.empty((n, d))
    th = np.empty(n)
    c = np.empty(n)
    lev = np.empty(d)
    for i in range(n):
        a = agg_n[i]
        for e in range(d):
            lev[e] = arms_n[i, e] - pivots[a, e]
        if d == 2:
            w = rot[a, 0]
            ang = abs(w)
            v[i, 0] = dc[a, 0] + w * -arms_n[i, 1]
            v[i, 1] = dc[a, 1] + w * arms_n[i, 0]
            perp[i, 0], perp[i, 1] = lev[0], lev[1]
            tang[i, 0], tang[i, 1] = -lev[1], lev[0]
        else:
            r0, r1, r2 = rot[a, 0], rot[a, 1], rot[a, 2]
            ang = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            v[i, 0] = dc[a, 0] + (r1 * arms_n[i, 2] - r2 * arms_n[i, 1])
            v[i, 1] = dc[a, 1] + (r2 * arms_n[i, 0] - r0 * arms_n[i, 2])
            v[i, 2] = dc[a, 2] + (r0 * arms_n[i, 1] - r1 * arms_n[i, 0])
            s = ang if ang > 0 else 1.0
            k0, k1, k2 = r0 / s, r1 / s, r2 / s
            kl = k0 * lev[0] + k1 * lev[1] + k2 * lev[2]
            perp[i, 0] = lev[0] - k0 * kl
            perp[i, 1] = lev[1] - k1 * kl
            perp[i, 2] = lev[2] - k2 * kl
            tang[i, 0] = k1 * lev[2] - k2 * lev[1]
            tang[i, 1] = k2 * lev[0] - k0 * lev[2]
            tang[i, 2] = k0 * lev[1] - k1 * lev[0]
        th[i] = ang
        ln = 0.0
        for e in range(d):
            ln += lev[e] * lev[e]
        c[i] = (0.5 * ang**2 + ang**3 / 6.0) * np.sqrt(ln)
        vv = 0.0
        for e in range(d):
            vv += v[i, e] * v[i, e]
        move = max(move, np.sqrt(vv) + c[i])
    return v, perp, tang, th, c, move
