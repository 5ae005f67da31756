"""Dense packings of rigid aggregates: compression of a periodic cell with collective
rearrangement.

Random sequential adsorption jams early for open fractal aggregates (about 7 % volume fraction
for 50-particle DLA aggregates in 3D): a new aggregate finds no hole, although the aggregates
already placed could make room by moving.  :func:`compress` lets them.  Each step

* shrinks the cell affinely (aggregate centres at fixed fractional coordinates, shapes and
  orientations unchanged) by a linear factor 1 − δ, which makes pairs overlap, then
* removes the overlaps by L-BFGS (scipy) over the rigid-body coordinates of all aggregates
  (centres, rotation vectors with the SO(3) left Jacobian) on the penalty ½ Σ (reach − r)² of
  the particle pairs closer than the hard-core reach 2R + min_gap (plus a margin; a numba
  cell-list kernel, images and an aggregate's own images included),
* and accepts the step when the RSA overlap kernel finds every pair at least ``min_gap`` apart.

δ starts at 2 %, grows by half after an accepted step (at most 5 %) and halves after a refused
one; below :data:`MIN_SHRINK` the packing has jammed and :class:`~.rsa.PlacementError` says
the fraction reached.  The aggregates stay rigid (their shapes, hence their fractal dimension,
are those of the start) and the van der Waals energy plays no part: the structure is a random
hard-core packing, as RSA's is, not a relaxed one.
"""
import numpy as np
import scipy.optimize

from .._jit import jit
from ..errors import plain
from ..rigid.bodies import left_jacobian, rotation_matrices
from ..neighbours import lattice_geometry
from .rsa import (PlacementError, bin_block, bin_of, block_bin, fits, needs_own_images,
                  particle_measure)

#: Jamming: compression stops when a linear shrink this small cannot be relaxed.
MIN_SHRINK = 1e-3


@jit
def _pose(centre, rot, body, inv):
    """Unwrapped and wrapped fractional positions of one aggregate (body (k, d) Å)."""
    k, d = body.shape
    unwrapped = np.empty((k, d))
    for p in range(k):
        for c in range(d):
            x = centre[c]
            for m in range(d):
                x += rot[c, m] * body[p, m]
            unwrapped[p, c] = x
    unwrapped = unwrapped @ inv
    return unwrapped, unwrapped - np.floor(unwrapped)


@jit
def _link(frac, nbin, head, nxt):
    """Cell list of the wrapped fractional positions ``frac``."""
    head[:] = -1
    for i in range(frac.shape[0]):
        b = bin_of(frac[i], nbin)
        nxt[i] = head[b]
        head[b] = i


@jit
def _overlaps(x, frac, agg, own, lattice, nbin, head, nxt, reach, forces):
    """Penalty ½ Σ (reach − r)² over the particle pairs (images included, an aggregate's own
    body-frame pairs excluded) closer than ``reach``; forces (N, d) = −gradient, Å.  Returns
    (penalty Å², largest overlap reach − r, Å)."""
    n, d = x.shape
    _link(frac, nbin, head, nxt)
    forces[:] = 0.0
    energy, worst = 0.0, 0.0
    nb = np.empty(d, np.int64)
    lo = np.empty(d, np.int64)
    hi = np.empty(d, np.int64)
    df = np.empty(d)
    disp = np.empty(d)
    reach2 = reach * reach
    nimg = 3**d
    for i in range(n):
        total = bin_block(frac[i], nbin, nb, lo, hi)
        for m in range(total):
            j = head[block_bin(m, nbin, lo, hi)]
            while j >= 0:
                same = agg[i] == agg[j]
                if j <= i or (same and not own[agg[i]]):
                    j = nxt[j]
                    continue
                for c in range(d):
                    t = frac[j, c] - frac[i, c]
                    df[c] = t - np.floor(t + 0.5)
                for mi in range(nimg):
                    code = mi
                    r2 = 0.0
                    for c in range(d):
                        disp[c] = 0.0
                    for k in range(d):
                        s = code % 3 - 1
                        code //= 3
                        for c in range(d):
                            disp[c] += (df[k] + s) * lattice[k, c]
                    for c in range(d):
                        r2 += disp[c] * disp[c]
                    if r2 >= reach2:
                        continue
                    if same:  # the body-frame pair itself is not an overlap
                        e2 = 0.0
                        for c in range(d):
                            e2 += (disp[c] - (x[j, c] - x[i, c])) ** 2
                        if e2 < 1e-12 * reach2:
                            continue
                    r = np.sqrt(r2)
                    h = reach - r
                    energy += 0.5 * h * h
                    worst = max(worst, h)
                    for c in range(d):
                        f = h * disp[c] / max(r, 1e-12 * reach)
                        forces[i, c] -= f
                        forces[j, c] += f
                j = nxt[j]
    return energy, worst


@jit
def _clear(centres, rots, body, starts, own, lattice, inv, nbin, frac, owner, head, nxt, reach2):
    """Whether every aggregate clears all others and its own images in ``lattice`` (centres
    in Å) by the RSA test; fills ``frac`` and the cell list for that lattice."""
    na = centres.shape[0]
    unwrapped = np.empty_like(frac)
    for a in range(na):
        lo, hi = starts[a], starts[a + 1]
        unwrapped[lo:hi], frac[lo:hi] = _pose(centres[a], rots[a], body[lo:hi], inv)
    _link(frac, nbin, head, nxt)
    for a in range(na):
        lo, hi = starts[a], starts[a + 1]
        if not fits(unwrapped[lo:hi], frac[lo:hi], frac, head, nxt, nbin, lattice, reach2,
                     own[a], owner, a):
            return False
    return True


class _Packing:
    """Rigid aggregates (centres, orientations, body-frame shapes) in a periodic cell."""

    def __init__(self, positions, index, lattice, reach, margin):
        order = np.argsort(index, kind="stable")
        self.order = order
        self.agg = np.asarray(index, dtype=np.int64)[order]
        pos = np.asarray(positions, dtype=float)[order]
        counts = np.bincount(self.agg)
        self.starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        na, d = len(counts), pos.shape[1]
        self.dim = d
        self.centres = np.add.reduceat(pos, self.starts[:-1], axis=0) / counts[:, None]
        self.body = pos - self.centres[self.agg]
        self.rots = np.repeat(np.eye(d)[None], na, axis=0)
        #: overlaps are removed at reach + 2 margin and accepted below reach + margin, so that
        #: the exact test at ``reach`` passes with room to spare
        self.reach, self.margin = float(reach), float(margin)
        self.arm = float(np.sqrt((self.body**2).sum(axis=1)).max(initial=0.0)) + 1e-300
        n = len(pos)
        self.frac, self.forces = np.empty_like(pos), np.empty_like(pos)
        self.nxt = np.empty(n, np.int64)
        self.set_lattice(lattice)

    def set_lattice(self, lattice):
        """Use ``lattice`` (Å; the centres already placed in it): bins, inverse, own-image
        flags."""
        self.lattice = np.asarray(lattice, dtype=float)
        _, perp = lattice_geometry(self.lattice, np.ones(self.dim, bool))
        reach = self.reach + 2 * self.margin
        if float(np.min(perp)) < reach:
            return False
        self.nbin = np.maximum(1, np.floor(perp / reach)).astype(np.int64)
        self.head = np.empty(int(np.prod(self.nbin)), np.int64)
        self.inv = np.linalg.inv(self.lattice)
        self.own = np.array([needs_own_images(self.body[lo:hi], perp, reach)
                             for lo, hi in zip(self.starts[:-1], self.starts[1:])])
        return True

    def clear(self):
        """The exact no-overlap test at ``reach`` (the RSA kernel)."""
        return _clear(self.centres, self.rots, self.body, self.starts, self.own, self.lattice,
                      self.inv, self.nbin, self.frac, self.agg, self.head, self.nxt,
                      self.reach**2)

    def _state(self, x, c0, r0):
        na, d = self.centres.shape
        q = x.reshape(na, -1)
        centres = c0 + q[:, :d]
        rot = q[:, d:] / self.arm
        rots = rotation_matrices(rot[:, 0] if d == 2 else rot, d) @ r0
        pos = centres[self.agg] + np.einsum("nij,nj->ni", rots[self.agg], self.body)
        return centres, rots, rot, pos

    def relax(self, maxiter):
        """Remove the overlaps at reach + 2 margin by L-BFGS over rigid-body coordinates
        (centres Å, rotations × largest arm); True (and the state kept) when every overlap
        is below the margin, else the state is restored."""
        na, d = self.centres.shape
        nrot = 1 if d == 2 else 3
        c0, r0 = self.centres.copy(), self.rots.copy()
        reach = self.reach + 2 * self.margin
        found = []

        def fun(x):
            centres, rots, rot, pos = self._state(x, c0, r0)
            u = pos @ self.inv
            self.frac[:] = u - np.floor(u)
            e, worst = _overlaps(pos, self.frac, self.agg, self.own, self.lattice, self.nbin,
                                 self.head, self.nxt, reach, self.forces)
            if worst < self.margin:
                found.append((centres, rots))
                raise _Cleared
            f = self.forces
            force = np.stack([np.bincount(self.agg, f[:, c], na) for c in range(d)], axis=1)
            arm = pos - centres[self.agg]
            if d == 2:
                tq = np.bincount(self.agg, arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0], na)[:, None]
            else:
                t = np.cross(arm, f)
                tq = np.stack([np.bincount(self.agg, t[:, c], na) for c in range(3)], axis=1)
                tq = np.einsum("aji,aj->ai", left_jacobian(rot), tq)
            return e, -np.concatenate([force, tq / self.arm], axis=1).ravel()

        try:
            scipy.optimize.minimize(fun, np.zeros(na * (d + nrot)), jac=True, method="L-BFGS-B",
                                    options={"maxiter": int(maxiter), "gtol": 0.0, "ftol": 0.0})
        except _Cleared:
            self.centres, self.rots = found[0]
            return True
        self.centres, self.rots = c0, r0
        return False

    def positions(self):
        """Particle positions in the input's order, every aggregate in one piece, Å."""
        pos = self.centres[self.agg] + np.einsum("nij,nj->ni", self.rots[self.agg], self.body)
        out = np.empty_like(pos)
        out[self.order] = pos
        return out


class _Cleared(Exception):
    """Raised inside the relaxation when no overlap is left."""


def compress(positions, index, cell, fraction, radius, min_gap, *, shrink=0.02, maxiter=300,
             progress=None):
    """Compress a non-overlapping periodic packing of rigid aggregates to ``fraction``.

    Parameters
    ----------
    positions : (N, d) array
        Particle positions, Å, every aggregate in one piece (as :func:`~.rsa.place` returns).
    index : (N,) int array
        Aggregate of each particle.
    cell : (d, d) array
        The periodic cell of ``positions``, rows are lattice vectors, Å.
    fraction : float
        Target area (2D) or volume (3D) fraction of the particles.
    radius, min_gap : float
        Particle radius and smallest surface gap between particles of different aggregates
        (and an aggregate and its images), Å.
    shrink : float
        First linear shrink of the cell per step (default 2 %); halved after a step whose
        overlaps the relaxation cannot remove, grown by half after one it can (at most 5 %).
    maxiter : int
        L-BFGS iterations of one relaxation.
    progress : callable, optional
        ``progress(step, fraction)`` after every accepted shrink.

    Returns ``(positions, cell)``: the compressed positions (same order, each aggregate in one
    piece) and cell, at ``fraction`` (to rounding).  Raises :class:`~.rsa.PlacementError` when
    the packing jams (the shrink falls below :data:`MIN_SHRINK`); the message says the fraction
    reached.
    """
    lattice = np.asarray(cell, dtype=float)
    positions = np.asarray(positions, dtype=float)
    index = np.asarray(index)
    d = len(lattice)
    if lattice.shape != (d, d) or not (np.isfinite(lattice).all() and np.linalg.det(lattice)):
        raise ValueError(f"cell must be a non-degenerate (d, d) lattice, Å; got {plain(cell)}")
    if positions.ndim != 2 or positions.shape[1] != d or not np.isfinite(positions).all():
        raise ValueError(f"positions must be finite (N, {d}) Å for a {d}D cell; got shape "
                         f"{positions.shape}")
    if index.shape != (len(positions),) or not np.issubdtype(index.dtype, np.integer) or \
            (index < 0).any():
        raise ValueError(f"index must be one non-negative aggregate number per particle "
                         f"({len(positions)}); got shape {index.shape}, dtype {index.dtype}")
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must lie in (0, 1), got {plain(fraction)}")
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive length in Å, got {plain(radius)}")
    if not (np.isfinite(min_gap) and min_gap >= 0):
        raise ValueError(f"min_gap must be a non-negative length in Å, got {plain(min_gap)}")
    if not 0 < shrink < 1:
        raise ValueError(f"shrink must lie in (0, 1), got {plain(shrink)}")
    measure = len(positions) * particle_measure(radius, d)
    current = measure / abs(np.linalg.det(lattice))
    pack = _Packing(positions, index, lattice, 2.0 * radius + min_gap, 1e-3 * radius)
    if not pack.clear():
        raise PlacementError(f"compress: the start packing has a gap below min_gap {min_gap:g} Å")
    delta, steps = float(shrink), 0
    while current < fraction * (1 - 1e-12):
        if delta < MIN_SHRINK:
            raise PlacementError(
                f"compression reached fraction {current:.4f} of the requested {fraction:.4f} "
                f"after {steps} shrinks: jammed ({len(pack.centres)} aggregates, min_gap "
                f"{min_gap:g} Å; no relaxation removed the overlaps of a {MIN_SHRINK:g} "
                "linear shrink). Lower the fraction or min_gap")
        factor = max(1.0 - delta, (current / fraction) ** (1.0 / d))
        old = pack.lattice, pack.centres
        pack.centres = pack.centres * factor
        ok = pack.set_lattice(old[0] * factor) and pack.relax(maxiter) and pack.clear()
        if not ok:
            pack.centres = old[1]
            pack.set_lattice(old[0])
            delta *= 0.5
            continue
        steps += 1
        current = measure / abs(np.linalg.det(pack.lattice))
        delta = min(1.5 * delta, 0.05)
        if progress is not None:
            progress(steps, current)
    return pack.positions(), pack.lattice
