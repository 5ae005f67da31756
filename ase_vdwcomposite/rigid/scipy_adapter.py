"""scipy's trust-region methods (``trust-exact``, ``trust-krylov``, ``trust-ncg``) on rigid-body
coordinates, with the step bound applied as a barrier: an unsafe trial point has infinite
energy, so scipy rejects it."""
import numpy as np
import scipy.optimize
import scipy.sparse

from ..errors import OverlapError
from .bodies import left_jacobian, rotation_matrices
from .result import HistoryRow, MinimiseResult


class RigidProblem:
    """The energy of ``system`` as scipy sees it: a function of coordinates x relative to the
    start pose (3D rotations as rotation vectors from the start orientation), its gradient
    exact through the SO(3) Jacobian and its Hessian exact at x_rot = 0 and transformed by it
    elsewhere; an unsafe step from the last accepted point ``anchor`` has infinite energy."""

    def __init__(self, system, method, fraction):
        self.system, self.method, self.fraction = system, method, fraction
        self.c0, self.r0 = system.centres.copy(), system.rotations.copy()
        self.keep = system.dof_ak >= 0
        self.anchor = np.zeros(system.ndof)
        self.cache = None
        self.hcache = {}

    def pose(self, x):
        """(centres, rotations, rotation vectors / angles) at x."""
        s, d = self.system, self.system.dim
        full = np.zeros(s.dof_ak.shape)
        full[self.keep] = x[s.dof_ak[self.keep]]
        rot = full[:, d:] / s.length
        return (self.c0 + full[:, :d], rotation_matrices(rot[:, 0] if d == 2 else rot, d)
                @ self.r0, rot)

    def evaluate(self, x, hessian=False):
        """(x, energy, forces, rotation vectors, Hessian or None), cached for the last x."""
        c = self.cache
        if c is not None and np.array_equal(c[0], x) and (c[4] is not None or not hessian):
            return c
        s = self.system
        centres, rotations, rot = self.pose(x)
        s.centres, s.rotations = centres, rotations  # for the safety bound
        try:
            e, f, hess = s.evaluate(centres, rotations, hessian=hessian)
        except OverlapError:
            e, f, hess = np.inf, None, None
        self.cache = (x.copy(), e, f, rot, hess if hessian else None)
        return self.cache

    def safe(self, x):
        """Whether the straight step from the last accepted point to x is safe."""
        if not np.isfinite(x).all():  # (a subproblem that overflowed)
            return False
        s = self.system
        ca, ra, _ = self.pose(self.anchor)
        cx, rx, _ = self.pose(x)
        s.centres, s.rotations = ca, ra
        q = s.step_between(ca, ra, cx, rx)
        alpha, _ = s.step_bound(q, self.fraction, s.well_gap)
        return alpha >= 1.0

    def fun(self, x):
        if not self.safe(x):
            return np.inf
        return self.evaluate(x)[1]

    def jac(self, x):
        _, e, f, rot, _ = self.evaluate(x)
        s = self.system
        if f is None:
            return np.full(s.ndof, np.nan)
        g = s.gradient(f, s.arms(self.pose(x)[1]))
        if s.dim == 3:
            full = np.zeros(s.dof_ak.shape)
            full[self.keep] = g[s.dof_ak[self.keep]]
            full[:, 3:] = np.einsum("aji,aj->ai", left_jacobian(rot), full[:, 3:])
            g = full[self.keep]
        return g

    def hess(self, x):
        _, e, f, rot, h = self.evaluate(x, hessian=True)
        s = self.system
        dense = self.method == "trust-exact"
        if f is None:  # scipy builds the model at rejected trial points too: any H will do
            return np.eye(s.ndof) if dense else scipy.sparse.identity(s.ndof, format="csr")
        hq = s.hessian(h, f, s.arms(self.pose(x)[1]), dense=dense)
        if s.dim == 3:
            jl = left_jacobian(rot)
            t = scipy.sparse.lil_matrix(scipy.sparse.eye(s.ndof))
            for a in range(s.dof_ak.shape[0]):
                idx = s.dof_ak[a, 3:]
                if (idx >= 0).all():
                    t[np.ix_(idx, idx)] = jl[a]
            t = t.tocsr()
            hq = t.T @ (hq @ t) if dense else (t.T @ (hq @ t)).tocsr()
            hq = np.asarray(hq) if dense else hq
        return hq

    def hessp(self, x, p):
        if "x" not in self.hcache or not np.array_equal(self.hcache["x"], x):
            self.hcache["x"], self.hcache["h"] = x.copy(), self.hess(x)
        return self.hcache["h"] @ p


def scipy_minimise(system, gtol, maxiter, method, fraction, callback):
    """scipy.optimize.minimize with ``method`` on a :class:`RigidProblem` to gtol (eV/Å);
    ``callback(system, res)`` after every accepted step.  Returns a
    :class:`~.result.MinimiseResult` (status ``"gradient"`` at gtol: the minimum test is the
    caller's)."""
    prob = RigidProblem(system, method, fraction)
    res = MinimiseResult.start(method, gtol)

    def cb(intermediate_result):
        prob.anchor = np.array(intermediate_result.x, dtype=float)
        res.nit += 1
        e = prob.evaluate(prob.anchor)[1]
        g = prob.jac(prob.anchor)
        res.history.append(HistoryRow(e, float(np.linalg.norm(g)), np.nan, np.nan))
        if callback is not None:
            system.centres, system.rotations = prob.pose(prob.anchor)[:2]
            callback(system, res)
        if np.linalg.norm(g) <= gtol:
            raise StopIteration

    x0 = np.zeros(system.ndof)
    prob.fun(x0)
    kwargs = {"jac": prob.jac, "callback": cb, "method": method,
              "options": {"maxiter": maxiter, "gtol": gtol}}
    if method == "trust-exact":
        kwargs["hess"] = prob.hess
    else:
        kwargs["hessp"] = prob.hessp
    out = scipy.optimize.minimize(prob.fun, x0, **kwargs)
    x = prob.anchor if len(res.history) else x0
    if out.success or out.status == 1 or np.isfinite(out.fun):
        xe = np.asarray(out.x, dtype=float)
        if np.isfinite(prob.fun(xe)) and prob.evaluate(xe)[1] <= prob.evaluate(x)[1]:
            x = xe
    centres, rotations, _ = prob.pose(x)
    system.centres, system.rotations = centres, rotations
    e, f, _ = system.evaluate(centres, rotations)
    gnorm = float(np.linalg.norm(system.gradient(f, system.arms())))
    res.energy = e
    if not res.finished(gnorm, gtol, maxiter):
        res.status = "no progress"
        res.message = f"no progress: scipy stopped ({out.message}), ‖g‖ = {gnorm:.3g} eV/Å"
    return res
