"""What a user would assemble instead, for the minimiser benchmark (2D only).

``PlainRigid2D``: the paper's recipe as a notebook would have it — the textbook Everaers
formula (paper eq. 1, equal radii) vectorised in numpy over *all* inter-aggregate pairs with the
minimum-image convention (no numba, no neighbour list), truncated at the cutoff, with analytic
gradient and Hessian in rigid-body coordinates (x, y, L·θ), driven by scipy's ``trust-exact``.
An overlapping trial point has infinite energy (so scipy rejects it).

``fire_rigid``: ASE's FIRE on Cartesian coordinates with the RigidAggregates constraint.
"""
import time

import numpy as np
import scipy.optimize

from ase_vdwcomposite.neighbours import aggregate_images


def everaers_textbook(r, R, sigma, A):
    """U, dU/dr, d²U/dr² of the textbook equal-radius Everaers formula (no care for digits)."""
    s = r * r
    s4 = s - 4 * R * R
    ua = -(A / 6) * (2 * R * R / s4 + 2 * R * R / s + np.log(s4 / s))
    dua_ds = -(A / 6) * (-2 * R * R / s4**2 - 2 * R * R / s**2 + 1 / s4 - 1 / s)
    d2ua_ds2 = -(A / 6) * (4 * R * R / s4**3 + 4 * R * R / s**3 - 1 / s4**2 + 1 / s**2)
    c = A * sigma**6 / 37800.0
    terms = [(r * r - 14 * R * r + 54 * R * R, 2 * r - 14 * R, 2.0, r - 2 * R, 1.0),
             (r * r + 14 * R * r + 54 * R * R, 2 * r + 14 * R, 2.0, r + 2 * R, 1.0),
             (r * r - 30 * R * R, 2 * r, 2.0, r, -2.0)]
    b = db = d2b = 0.0
    for p, dp, d2p, x, w in terms:
        inv = 1.0 / x
        i2 = inv * inv
        i7 = i2 * i2 * i2 * inv
        b = b + w * p * i7
        db = db + w * i7 * (dp - 7 * p * inv)
        d2b = d2b + w * i7 * (d2p - 14 * dp * inv + 56 * p * i2)
    ur = c * b / r
    dur = c * (db / r - b / r**2)
    d2ur = c * (d2b / r - 2 * db / r**2 + 2 * b / r**3)
    return ua + ur, 2 * r * dua_ds + dur, 2 * dua_ds + 4 * s * d2ua_ds2 + d2ur


class PlainRigid2D:
    """Energy, gradient and Hessian over (x, y, L·θ) per aggregate, numpy only (2D)."""

    def __init__(self, atoms, radius, sigma, hamaker, cutoff, length=None):
        pos = atoms.positions[:, :2]
        cell = atoms.cell.array[:2, :2]
        tags = atoms.get_tags()
        img = aggregate_images(pos, cell, np.array([True, True]), tags, 2 * radius)
        u = pos + img @ cell
        _, self.agg = np.unique(tags, return_inverse=True)
        self.na = self.agg.max() + 1
        cnt = np.bincount(self.agg)
        self.c0 = np.stack([np.bincount(self.agg, u[:, k]) / cnt for k in range(2)], 1)
        self.body = u - self.c0[self.agg]
        self.box = np.diag(cell)
        i, j = np.triu_indices(len(pos), 1)
        keep = self.agg[i] != self.agg[j]
        self.i, self.j = i[keep], j[keep]
        self.R, self.sigma, self.A, self.rc = radius, sigma, hamaker, cutoff
        self.L = radius if length is None else length
        self.nfev = self.nhev = 0

    def _geometry(self, x):
        q = x.reshape(self.na, 3)
        th = q[:, 2] / self.L
        c, s = np.cos(th)[self.agg], np.sin(th)[self.agg]
        b = self.body
        arm = np.stack([c * b[:, 0] - s * b[:, 1], s * b[:, 0] + c * b[:, 1]], 1)
        r = self.c0[self.agg] + q[self.agg, :2] + arm
        d = r[self.j] - r[self.i]
        d -= self.box * np.round(d / self.box)
        dist = np.sqrt((d * d).sum(1))
        return arm, d, dist

    def fun(self, x):
        self.nfev += 1
        _, _, dist = self._geometry(x)
        inside = dist < self.rc
        if (dist[inside] <= 2 * self.R).any():
            return np.inf
        return float(everaers_textbook(dist[inside], self.R, self.sigma, self.A)[0].sum())

    def _pair_terms(self, x):
        arm, d, dist = self._geometry(x)
        inside = dist < self.rc
        d, dist = d[inside], dist[inside]
        u, du, d2u = everaers_textbook(dist, self.R, self.sigma, self.A)
        return arm, d, dist, du, d2u, self.i[inside], self.j[inside]

    def _forces(self, d, dist, du, i, j):
        fj = -(du / dist)[:, None] * d  # force on j from i
        n = len(self.agg)
        return np.stack([np.bincount(j, fj[:, k], n) - np.bincount(i, fj[:, k], n)
                         for k in range(2)], 1)

    def jac(self, x):
        arm, d, dist, du, _, i, j = self._pair_terms(x)
        f = self._forces(d, dist, du, i, j)
        tq = arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0]
        g = np.empty((self.na, 3))
        for k in range(2):
            g[:, k] = -np.bincount(self.agg, f[:, k], self.na)
        g[:, 2] = -np.bincount(self.agg, tq, self.na) / self.L
        return g.ravel()

    def hess(self, x):
        self.nhev += 1
        arm, d, dist, du, d2u, i, j = self._pair_terms(x)
        n = d / dist[:, None]
        a, b = (d2u - du / dist), du / dist
        k = a[:, None, None] * (n[:, :, None] * n[:, None, :]) + b[:, None, None] * np.eye(2)

        def jac_of(p):
            jm = np.zeros((len(p), 2, 3))
            jm[:, 0, 0] = jm[:, 1, 1] = 1.0
            jm[:, 0, 2] = -arm[p, 1] / self.L
            jm[:, 1, 2] = arm[p, 0] / self.L
            return jm

        ji, jj = jac_of(i), jac_of(j)
        kji, kjj = k @ ji, k @ jj
        ai, aj = self.agg[i], self.agg[j]
        na = self.na
        h = np.zeros((na * na, 9))
        for blocks, rows, cols in ((np.swapaxes(ji, 1, 2) @ kji, ai, ai),
                                   (np.swapaxes(jj, 1, 2) @ kjj, aj, aj),
                                   (-(np.swapaxes(ji, 1, 2) @ kjj), ai, aj),
                                   (-(np.swapaxes(jj, 1, 2) @ kji), aj, ai)):
            flat = rows * na + cols
            for e in range(9):
                h[:, e] += np.bincount(flat, blocks.reshape(-1, 9)[:, e], na * na)
        h = h.reshape(na, na, 3, 3)
        f = self._forces(d, dist, du, i, j)
        curv = np.bincount(self.agg, (f * arm).sum(1), na) / self.L**2  # rotation curvature
        h[np.arange(na), np.arange(na), 2, 2] += curv
        return h.transpose(0, 2, 1, 3).reshape(3 * na, 3 * na)

    def minimise(self, gtol, maxiter=20000, time_limit=None):
        """scipy trust-exact; returns (x, result, wall seconds)."""
        t0 = time.perf_counter()

        def stop(intermediate_result):
            if time_limit is not None and time.perf_counter() - t0 > time_limit:
                raise StopIteration

        out = scipy.optimize.minimize(self.fun, np.zeros(3 * self.na), jac=self.jac,
                                      hess=self.hess, method="trust-exact", callback=stop,
                                      options={"gtol": gtol, "maxiter": maxiter})
        return out.x, out, time.perf_counter() - t0

    def positions(self, x):
        q = x.reshape(self.na, 3)
        arm = self._geometry(x)[0]
        return self.c0[self.agg] + q[self.agg, :2] + arm


def fire_rigid(atoms, gtol, gradient_norm, max_steps=200000, time_limit=None, maxstep=0.2):
    """ASE FIRE with RigidAggregates on Cartesian coordinates until ``gradient_norm(atoms)``
    ≤ gtol; returns (steps, wall seconds, converged)."""
    from ase.optimize import FIRE
    t0 = time.perf_counter()
    opt = FIRE(atoms, logfile=None, maxstep=maxstep)
    steps = 0
    for _ in opt.irun(fmax=0.0, steps=max_steps):
        steps += 1
        if steps % 10 == 0 and gradient_norm(atoms) <= gtol:
            return steps, time.perf_counter() - t0, True
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            break
    return steps, time.perf_counter() - t0, gradient_norm(atoms) <= gtol
