"""scipy's trust-region methods (``trust-exact``, ``trust-krylov``, ``trust-ncg``) on rigid-body
coordinates, with the step bound applied as a barrier: an unsafe trial point has infinite
energy, so scipy rejects it."""
import numpy as np
import scipy.optimize
import scipy.sparse

from ..errors import OverlapError
from .bodies import left_jacobian, rotation_matrices
from .result import HistoryRow, MinimiseResult


def scipy_minimise(system, gtol, maxiter, method, fraction, callback):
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

    res = MinimiseResult.start(method, gtol)

    def cb(intermediate_result):
        x = intermediate_result.x
        state["anchor"] = np.array(x, dtype=float)
        res.nit += 1
        _, e, f, rot, _ = evaluate(state["anchor"])
        g = jac(state["anchor"])
        res.history.append(HistoryRow(e, float(np.linalg.norm(g)), np.nan, np.nan))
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
    if not res.finished(gnorm, gtol, maxiter):
        res.status = "no progress"
        res.message = f"no progress: scipy stopped ({out.message}), ‖g‖ = {gnorm:.3g} eV/Å"
    return res
