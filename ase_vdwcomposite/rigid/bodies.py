"""Rigid aggregates: particle coordinates ↔ rigid-body coordinates, for d = 2 or 3.

A rigid body ``a`` is a set of particles ``n`` with fixed body-frame vectors ``b_n`` (Å, centred on
the body's centre of mass).  Its pose is a centre ``c_a`` (Å) and a rotation ``R_a`` (d × d,
proper), and its particles sit at (unwrapped) positions

    u_n = c_a + R_a b_n .

Rotations are parametrised by an angle θ (2D, rad) or a rotation vector φ (3D, rad, axis × angle)
*relative to a reference orientation* R0:  R = exp([φ]×) R0.  Generalised forces follow from
particle forces f_n with arms ``a_n = R_a b_n``: force F_a = Σ f_n and torque τ_a = Σ a_n × f_n
(2D: the scalar z component).  Then −∂E/∂c = F and −∂E/∂θ = τ exactly in 2D; in 3D
−∂E/∂φ = J_l(φ)ᵀ τ with :func:`left_jacobian`, which is the identity at φ = 0.

Array names carry their index: ``_n`` particles, ``_a`` aggregates.

The compiled kernels (``_moments``, ``_rotations2``/``_rotations3``, ``_posed``, ``_residual``,
``_pose_sums``, ``_angular2``/``_angular3``, ``_pose_field``) compute
what :meth:`RigidBodies.fit`, :meth:`~RigidBodies.positions` and :meth:`~RigidBodies.project`
do, in a few passes instead of ~60 array operations: they serve the constraint's per-call path
(``atoms.get_forces()``, ``set_positions``).  The array forms are the reference the tests
compare the kernels with, and what the minimiser uses, so that its trajectories (and the
committed results) keep their rounding.
"""
import functools

import numpy as np

from .._jit import jit


def group(tags):
    """Aggregates from tags: ``(agg_n, tags_a)``, aggregate index 0…A−1 of every particle (in
    order of increasing tag) and the tag of every aggregate."""
    tags = np.asarray(tags)
    tags_a, agg_n = np.unique(tags, return_inverse=True)
    return agg_n.reshape(-1).astype(np.intp), tags_a


def rotation_matrices(angles, dim):
    """Rotation matrices from angles (2D: (A,) rad) or rotation vectors (3D: (A, 3) rad);
    (A, d, d).  Rodrigues' formula with series for small angles (exact to rounding at 0)."""
    angles = np.asarray(angles, dtype=float)
    if dim == 2:
        c, s = np.cos(angles), np.sin(angles)
        out = np.empty(c.shape + (2, 2))
        out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
        return out
    phi = angles.reshape(-1, 3)
    t2 = np.einsum("ak,ak->a", phi, phi)
    t = np.sqrt(t2)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    # sin t / t and (1 − cos t) / t², with Taylor series below 1e-4 (error < 1e-17)
    a = np.where(small, 1 - t2 / 6 + t2 * t2 / 120, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - np.cos(ts)) / ts**2)
    k = skew(phi)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


def skew(v):
    """[v]× for (A, 3) vectors: (A, 3, 3) with [v]× w = v × w."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], -2)


def rotation_angles(rotations):
    """Inverse of :func:`rotation_matrices`: 2D angles in (−π, π], 3D rotation vectors of
    length ≤ π, from (A, d, d) proper rotations."""
    rotations = np.asarray(rotations, dtype=float)
    if rotations.shape[-1] == 2:
        return np.arctan2(rotations[:, 1, 0], rotations[:, 0, 0])
    # axis from the antisymmetric part, angle from atan2 (accurate at 0 and near π)
    w = 0.5 * np.stack([rotations[:, 2, 1] - rotations[:, 1, 2],
                        rotations[:, 0, 2] - rotations[:, 2, 0],
                        rotations[:, 1, 0] - rotations[:, 0, 1]], -1)
    s = np.linalg.norm(w, axis=1)
    c = 0.5 * (np.trace(rotations, axis1=1, axis2=2) - 1)
    t = np.arctan2(s, c)
    out = np.where((s > 1e-12)[:, None], w * (t / np.where(s > 0, s, 1))[:, None], w)
    near_pi = c < -0.99
    if near_pi.any():
        # sin t is tiny: take the axis from the symmetric part R + Rᵀ = 2 cos t I + 2(1−cos t) k kᵀ
        for a in np.flatnonzero(near_pi):
            m = (rotations[a] + rotations[a].T) / 2 - c[a] * np.eye(3)
            col = np.argmax(np.diag(m))
            axis = m[:, col] / np.linalg.norm(m[:, col])
            if axis @ w[a] < 0:
                axis = -axis
            out[a] = axis * t[a]
    return out


def left_jacobian(phi):
    """Left Jacobian J_l(φ) of SO(3), (A, 3, 3): d exp([φ]×) = [J_l(φ) dφ]× exp([φ]×)."""
    phi = np.asarray(phi, dtype=float).reshape(-1, 3)
    t2 = np.einsum("ak,ak->a", phi, phi)
    t = np.sqrt(t2)
    small = t < 1e-3
    ts = np.where(small, 1.0, t)
    b = np.where(small, 0.5 - t2 / 24 + t2 * t2 / 720, (1 - np.cos(ts)) / ts**2)
    c = np.where(small, 1 / 6 - t2 / 120 + t2 * t2 / 5040, (ts - np.sin(ts)) / ts**3)
    k = skew(phi)
    return np.eye(3) + b[:, None, None] * k + c[:, None, None] * (k @ k)


def cross(a, f):
    """a × f for (N, d) rows: (N,) z component in 2D, (N, 3) in 3D."""
    if a.shape[1] == 2:
        return a[:, 0] * f[:, 1] - a[:, 1] * f[:, 0]
    return np.cross(a, f)


@jit
def _cofactor3(x, out):
    """Cofactor matrix of a 3 × 3 ``x`` into ``out``; returns det x (x⁻ᵀ = cof / det)."""
    out[0, 0] = x[1, 1] * x[2, 2] - x[1, 2] * x[2, 1]
    out[0, 1] = x[1, 2] * x[2, 0] - x[1, 0] * x[2, 2]
    out[0, 2] = x[1, 0] * x[2, 1] - x[1, 1] * x[2, 0]
    out[1, 0] = x[0, 2] * x[2, 1] - x[0, 1] * x[2, 2]
    out[1, 1] = x[0, 0] * x[2, 2] - x[0, 2] * x[2, 0]
    out[1, 2] = x[0, 1] * x[2, 0] - x[0, 0] * x[2, 1]
    out[2, 0] = x[0, 1] * x[1, 2] - x[0, 2] * x[1, 1]
    out[2, 1] = x[0, 2] * x[1, 0] - x[0, 0] * x[1, 2]
    out[2, 2] = x[0, 0] * x[1, 1] - x[0, 1] * x[1, 0]
    return x[0, 0] * out[0, 0] + x[0, 1] * out[0, 1] + x[0, 2] * out[0, 2]


@jit
def _polar3(m, out):
    """The rotation of the polar decomposition of a 3 × 3 ``m`` with det m > 0 (then the Kabsch
    rotation) by the scaled Newton iteration X ← (ζX + X⁻ᵀ/ζ)/2, into ``out``.  Returns False
    when m is too close to singular (planar or linear bodies) or has det ≤ 0: use the SVD."""
    x = m.copy()
    cof = np.empty((3, 3))
    norm = np.sqrt((m * m).sum())
    if norm == 0.0:
        return False
    det = _cofactor3(x, cof)
    if not det > 1e-9 * norm ** 3:
        return False
    for it in range(40):
        nx = np.sqrt((x * x).sum())
        ninv = np.sqrt((cof * cof).sum()) / abs(det)
        zeta = np.sqrt(ninv / nx) if it < 6 else 1.0
        change = 0.0
        for k in range(3):
            for q in range(3):
                y = 0.5 * (zeta * x[k, q] + cof[k, q] / (det * zeta))
                change += (y - x[k, q]) ** 2
                x[k, q] = y
        det = _cofactor3(x, cof)
        if change < 1e-30 and it >= 6:
            break
    out[:, :] = x
    return True


@jit
def _moments(u_n, agg_n, body_n, m_n, na):
    """(centres_a, M_a = Σ m (u − c) bᵀ) of unwrapped positions: the sums of the fit."""
    n, d = u_n.shape
    mass = np.zeros(na)
    c = np.zeros((na, d))
    for i in range(n):
        a = agg_n[i]
        mass[a] += m_n[i]
        for k in range(d):
            c[a, k] += m_n[i] * u_n[i, k]
    for a in range(na):
        for k in range(d):
            c[a, k] /= mass[a]
    mm = np.zeros((na, d, d))
    for i in range(n):
        a = agg_n[i]
        for k in range(d):
            x = (u_n[i, k] - c[a, k]) * m_n[i]
            for q in range(d):
                mm[a, k, q] += x * body_n[i, q]
    return c, mm


@jit
def _rotations2(mm):
    """2D fitted rotations (A, 2, 2) from the moments (the angle of the antisymmetric part)."""
    rot = np.zeros(mm.shape)
    for a in range(mm.shape[0]):
        t = np.arctan2(mm[a, 1, 0] - mm[a, 0, 1], mm[a, 0, 0] + mm[a, 1, 1])
        rot[a, 0, 0], rot[a, 0, 1] = np.cos(t), -np.sin(t)
        rot[a, 1, 0], rot[a, 1, 1] = np.sin(t), np.cos(t)
    return rot


@jit
def _rotations3(mm, rank_a):
    """3D fitted (Kabsch) rotations (A, 3, 3): the polar iteration for general bodies, the SVD
    for planar and linear ones, the identity for single particles."""
    rot = np.zeros(mm.shape)
    for a in range(mm.shape[0]):
        if rank_a[a] == 0:
            for k in range(3):
                rot[a, k, k] = 1.0
        elif rank_a[a] == 3 and _polar3(mm[a], rot[a]):
            pass  # a general body: no LAPACK call
        else:
            uu, _, vt = np.linalg.svd(mm[a])
            r = uu @ vt
            if np.linalg.det(r) < 0:
                for k in range(3):
                    uu[k, 2] = -uu[k, 2]
                r = uu @ vt
            rot[a] = r
    return rot


@jit
def _residual(u_n, agg_n, posed_n, na):
    """rms residual (A,) Å of the rigid positions ``posed_n`` against ``u_n``."""
    n, d = u_n.shape
    res = np.zeros(na)
    count = np.zeros(na)
    for i in range(n):
        a = agg_n[i]
        count[a] += 1.0
        for k in range(d):
            res[a] += (posed_n[i, k] - u_n[i, k]) ** 2
    for a in range(na):
        res[a] = np.sqrt(res[a] / max(count[a], 1.0))
    return res


@jit
def _posed(agg_n, body_n, c, rot, out_n):
    """Particle positions c_a + R_a b_n into ``out_n``."""
    n, d = body_n.shape
    for i in range(n):
        a = agg_n[i]
        for k in range(d):
            x = c[a, k]
            for q in range(d):
                x += rot[a, k, q] * body_n[i, q]
            out_n[i, k] = x


@jit
def _pose_sums(agg_n, body_n, rot, m_n, vec_n):
    """Per aggregate the mass (A,), total (A, d), torque (A, 3) and inertia (A, 3, 3; 2D: the
    zz entry) of vectors ``vec_n`` (N, ≥ d, any strides: a 2D scene's (N, 3) forces are read in
    place) with masses ``m_n``, at arms R_a b_n for the rotations ``rot``."""
    n, d = body_n.shape
    na = rot.shape[0]
    mass = np.zeros(na)
    total = np.zeros((na, d))
    tq = np.zeros((na, 3))
    inertia = np.zeros((na, 3, 3))
    for i in range(n):
        a = agg_n[i]
        mi = m_n[i]
        mass[a] += mi
        if d == 2:
            x = rot[a, 0, 0] * body_n[i, 0] + rot[a, 0, 1] * body_n[i, 1]
            y = rot[a, 1, 0] * body_n[i, 0] + rot[a, 1, 1] * body_n[i, 1]
            fx, fy = vec_n[i, 0], vec_n[i, 1]
            total[a, 0] += fx
            total[a, 1] += fy
            tq[a, 2] += x * fy - y * fx
            inertia[a, 2, 2] += mi * (x * x + y * y)
        else:
            b0, b1, b2 = body_n[i, 0], body_n[i, 1], body_n[i, 2]
            x = rot[a, 0, 0] * b0 + rot[a, 0, 1] * b1 + rot[a, 0, 2] * b2
            y = rot[a, 1, 0] * b0 + rot[a, 1, 1] * b1 + rot[a, 1, 2] * b2
            z = rot[a, 2, 0] * b0 + rot[a, 2, 1] * b1 + rot[a, 2, 2] * b2
            fx, fy, fz = vec_n[i, 0], vec_n[i, 1], vec_n[i, 2]
            total[a, 0] += fx
            total[a, 1] += fy
            total[a, 2] += fz
            tq[a, 0] += y * fz - z * fy
            tq[a, 1] += z * fx - x * fz
            tq[a, 2] += x * fy - y * fx
            a2 = x * x + y * y + z * z
            inertia[a, 0, 0] += mi * (a2 - x * x)
            inertia[a, 1, 1] += mi * (a2 - y * y)
            inertia[a, 2, 2] += mi * (a2 - z * z)
            inertia[a, 0, 1] -= mi * x * y
            inertia[a, 0, 2] -= mi * x * z
            inertia[a, 1, 2] -= mi * y * z
    if d == 3:
        for a in range(na):
            inertia[a, 1, 0] = inertia[a, 0, 1]
            inertia[a, 2, 0] = inertia[a, 0, 2]
            inertia[a, 2, 1] = inertia[a, 1, 2]
    return mass, total, tq, inertia


@jit
def _angular2(tq, inertia, rank_a):
    """2D angular accelerations τ/I (A, 3; z entry), 0 for single particles."""
    alpha = np.zeros(tq.shape)
    for a in range(tq.shape[0]):
        if rank_a[a] > 0:
            alpha[a, 2] = tq[a, 2] / inertia[a, 2, 2]
    return alpha


@jit
def _angular3(tq, inertia, rank_a):
    """3D angular accelerations I⁺τ (A, 3): cofactors for a general body (I positive
    definite), the eigen pseudo-inverse for a linear one (a zero moment about its axis)."""
    alpha = np.zeros(tq.shape)
    cof = np.empty((3, 3))
    for a in range(tq.shape[0]):
        if rank_a[a] == 0:
            continue
        if rank_a[a] == 3:
            det = _cofactor3(inertia[a], cof)
            for q in range(3):  # I⁻¹ τ = cof τ / det (I symmetric)
                alpha[a, q] = (cof[q, 0] * tq[a, 0] + cof[q, 1] * tq[a, 1]
                               + cof[q, 2] * tq[a, 2]) / det
            continue
        w, v = np.linalg.eigh(inertia[a])
        cut = 1e-10 * np.abs(w).max()
        for k in range(3):
            if abs(w[k]) > cut:
                proj = v[0, k] * tq[a, 0] + v[1, k] * tq[a, 1] + v[2, k] * tq[a, 2]
                for q in range(3):
                    alpha[a, q] += v[q, k] * proj / w[k]
    return alpha


@jit
def _pose_field(agg_n, body_n, rot, m_n, mass, total, alpha, out_n):
    """m_n (F_a / M_a + α_a × a_n) into ``out_n`` (N, ≥ d, any strides; columns beyond d set
    to 0), arms a_n = R_a b_n (2D: α along z)."""
    n, d = body_n.shape
    for i in range(n):
        a = agg_n[i]
        mi = m_n[i]
        if d == 2:
            x = rot[a, 0, 0] * body_n[i, 0] + rot[a, 0, 1] * body_n[i, 1]
            y = rot[a, 1, 0] * body_n[i, 0] + rot[a, 1, 1] * body_n[i, 1]
            out_n[i, 0] = mi * (total[a, 0] / mass[a] - alpha[a, 2] * y)
            out_n[i, 1] = mi * (total[a, 1] / mass[a] + alpha[a, 2] * x)
        else:
            b0, b1, b2 = body_n[i, 0], body_n[i, 1], body_n[i, 2]
            x = rot[a, 0, 0] * b0 + rot[a, 0, 1] * b1 + rot[a, 0, 2] * b2
            y = rot[a, 1, 0] * b0 + rot[a, 1, 1] * b1 + rot[a, 1, 2] * b2
            z = rot[a, 2, 0] * b0 + rot[a, 2, 1] * b1 + rot[a, 2, 2] * b2
            out_n[i, 0] = mi * (total[a, 0] / mass[a] + alpha[a, 1] * z - alpha[a, 2] * y)
            out_n[i, 1] = mi * (total[a, 1] / mass[a] + alpha[a, 2] * x - alpha[a, 0] * z)
            out_n[i, 2] = mi * (total[a, 2] / mass[a] + alpha[a, 0] * y - alpha[a, 1] * x)
        for k in range(d, out_n.shape[1]):
            out_n[i, k] = 0.0


class RigidBodies:
    """Membership and body-frame vectors of rigid aggregates.

    Parameters
    ----------
    agg_n : (N,) int
        Aggregate index 0…A−1 of every particle (see :func:`group`).
    body_n : (N, d) float
        Body-frame vector of every particle, Å, centred on its aggregate's centre of mass.
    masses_n : (N,) float, optional
        Masses, amu (default 1); they weight centres and the projection of momenta.
    """

    def __init__(self, agg_n, body_n, masses_n=None):
        self.agg_n = np.asarray(agg_n, dtype=np.intp)
        self.body_n = np.asarray(body_n, dtype=float)
        self.natoms, self.dim = self.body_n.shape
        self.naggregates = int(self.agg_n.max()) + 1 if self.natoms else 0
        self.masses_n = (np.ones(self.natoms) if masses_n is None
                         else np.asarray(masses_n, dtype=float))
        self.mass_a = np.bincount(self.agg_n, self.masses_n, self.naggregates)
        self.count_a = np.bincount(self.agg_n, minlength=self.naggregates)
        # order/starts: particles grouped by aggregate, for reduceat sums
        self._order = np.argsort(self.agg_n, kind="stable")
        self._starts = np.concatenate(([0], np.cumsum(self.count_a)[:-1]))

    @functools.cached_property
    def rank_a(self):
        """Rank of each body's shape (A,): 0 single particle, 1 linear, else d (computed on
        first use: bodies made only for their centres never need it)."""
        return self._ranks()

    @classmethod
    def from_positions(cls, positions_n, tags, masses_n=None):
        """Bodies from *unwrapped* positions (N, d), Å (every aggregate in one piece), and tags.
        Returns ``(bodies, centres_a)``; the reference orientation is the identity."""
        positions_n = np.asarray(positions_n, dtype=float)
        agg_n, _ = group(tags)
        bodies = cls(agg_n, np.zeros_like(positions_n), masses_n)
        centres_a = bodies.centres(positions_n)
        # the membership (masses, counts, order) is that of the probe: only the vectors change
        bodies.body_n = positions_n - centres_a[agg_n]
        return bodies, centres_a

    def sum(self, values_n):
        """Σ over the particles of each aggregate: (A, ...) from (N, ...)."""
        values_n = np.asarray(values_n)
        return np.add.reduceat(values_n[self._order], self._starts, axis=0)

    def centres(self, positions_n):
        """Centres of mass (A, d) of unwrapped positions (N, d), Å."""
        return self.sum(positions_n * self.masses_n[:, None]) / self.mass_a[:, None]

    def _ranks(self):
        """Rank of each body's shape: 0 single particle, 1 linear, else d (2D: 2, 3D: 3)."""
        if not self.natoms:
            return np.zeros(0, dtype=int)
        g = self.sum(np.einsum("ni,nj->nij", self.body_n, self.body_n))
        ev = np.linalg.eigvalsh(g)
        scale = np.maximum(ev[:, -1], 1e-300)
        return (ev > 1e-12 * scale[:, None]).sum(axis=1) * (self.count_a > 1)

    def rotational_dof(self):
        """Rotational degrees of freedom per aggregate (A,): 2D 0/1, 3D 0/2/3."""
        if self.dim == 2:
            return (self.rank_a > 0).astype(int)
        return np.choose(np.minimum(self.rank_a, 2), [0, 2, 3])

    def positions(self, centres_a, rotations_a):
        """Unwrapped particle positions (N, d), Å, from centres (A, d) and rotations (A, d, d)."""
        a = self.agg_n
        return centres_a[a] + np.einsum("nij,nj->ni", rotations_a[a], self.body_n)

    def fit(self, positions_n):
        """Closest rigid poses to unwrapped positions (N, d) (mass-weighted least squares,
        Kabsch): ``(centres_a, rotations_a, rms_a)`` with rms the residual per aggregate, Å.
        Single particles get the identity; a linear 3D body a rotation about its axis that is
        arbitrary (it moves no particle)."""
        positions_n = np.asarray(positions_n, dtype=float)
        centres_a, rot = self.pose(positions_n)
        res = positions_n - self.positions(centres_a, rot)
        rms = np.sqrt(self.sum(np.einsum("ni,ni->n", res, res)) / self.count_a)
        return centres_a, rot, rms

    def pose(self, positions_n):
        """``(centres_a, rotations_a)`` of :meth:`fit` (the same arrays), without the
        residual."""
        positions_n = np.asarray(positions_n, dtype=float)
        centres_a = self.centres(positions_n)
        rel = (positions_n - centres_a[self.agg_n]) * self.masses_n[:, None]
        m = self.sum(np.einsum("ni,nj->nij", rel, self.body_n))  # Σ m u' bᵀ
        if self.dim == 2:
            ang = np.arctan2(m[:, 1, 0] - m[:, 0, 1], m[:, 0, 0] + m[:, 1, 1])
            rot = rotation_matrices(ang, 2)
        else:
            u, _, vt = np.linalg.svd(m)
            det = np.sign(np.linalg.det(u @ vt))
            det[det == 0] = 1
            u[:, :, 2] *= det[:, None]
            rot = u @ vt
            rot[self.rank_a == 0] = np.eye(3)
        return centres_a, rot

    def arms(self, rotations_a):
        """Arms a_n = R_a b_n (N, d), Å."""
        return np.einsum("nij,nj->ni", rotations_a[self.agg_n], self.body_n)

    def generalised_forces(self, forces_n, arms_n):
        """Force (A, d), eV/Å, and torque, eV (2D: (A,) z component; 3D: (A, 3)), on every
        aggregate from particle forces (N, d) and arms (N, d)."""
        return self.sum(forces_n), self.sum(cross(arms_n, forces_n))

    def inertia(self, arms_n, masses_n=None):
        """Inertia, amu·Å²: 2D (A,) Σ m|a|², 3D (A, 3, 3) Σ m(|a|² I − a aᵀ)."""
        m = self.masses_n if masses_n is None else masses_n
        a2 = np.einsum("ni,ni->n", arms_n, arms_n)
        if self.dim == 2:
            return self.sum(m * a2)
        t = a2[:, None, None] * np.eye(3) - np.einsum("ni,nj->nij", arms_n, arms_n)
        return self.sum(m[:, None, None] * t)

    def project(self, vectors_n, arms_n, masses_n=None):
        """Rigid-body part of particle vectors (N, d) (forces or momenta): the field
        m_n (A_a + α_a × a_n) with the same total and the same moment Σ a × v per aggregate.
        Masses default to the bodies' own."""
        m = self.masses_n if masses_n is None else np.asarray(masses_n, dtype=float)
        total, moment = self.generalised_forces(vectors_n, arms_n)
        inertia = self.inertia(arms_n, m)
        lin = total / self.sum(m)[:, None]
        turns = self.rank_a > 0  # single particles do not turn (their arms are rounding noise)
        if self.dim == 2:
            alpha = np.divide(moment, inertia, out=np.zeros_like(moment), where=turns)
            ang = alpha[self.agg_n][:, None] * np.stack([-arms_n[:, 1], arms_n[:, 0]], -1)
        else:
            alpha = np.einsum("aij,aj->ai", np.linalg.pinv(inertia, rcond=1e-10, hermitian=True),
                              moment) * turns[:, None]
            ang = np.cross(alpha[self.agg_n], arms_n)
        return m[:, None] * (lin[self.agg_n] + ang)

    def project_at(self, positions_n, vectors_n, masses_n=None):
        """:meth:`project` at the pose :meth:`fit` finds for the unwrapped positions (N, d), in
        compiled passes; returns a new (N, d) array."""
        out = np.array(vectors_n, dtype=float)
        self.project_rigid(self.fitted_pose(positions_n)[1], out, masses_n)
        return out

    def project_rigid(self, rotations_a, vectors_n, masses_n=None):
        """In place: particle vectors (N, d), or (N, 3) of a 2D scene (z set to 0), become their
        rigid-body part (:meth:`project`) for bodies at the rotations (A, d, d); compiled, read
        and written in place (what ``atoms.get_forces()`` spends on the constraint)."""
        agg, body, rank = self._kernel_args()
        m = self.masses_n if masses_n is None else np.asarray(masses_n, dtype=float)
        rot = np.asarray(rotations_a, dtype=float)
        mass, total, tq, inertia = _pose_sums(agg, body, rot, m, vectors_n)
        alpha = (_angular2 if self.dim == 2 else _angular3)(tq, inertia, rank)
        _pose_field(agg, body, rot, m, mass, total, alpha, vectors_n)
        return vectors_n

    def rigid_positions(self, positions_n):
        """The closest rigid positions (N, d) to unwrapped ``positions_n``: :meth:`fit`'s poses
        applied to the bodies, compiled (the constraint's ``adjust_positions``)."""
        return self.posed(*self.fitted_pose(positions_n))

    def posed(self, centres_a, rotations_a):
        """Particle positions c_a + R_a b_n (N, d), Å: :meth:`positions`, compiled."""
        agg, body, _ = self._kernel_args()
        out = np.empty((self.natoms, self.dim))
        _posed(agg, body, np.asarray(centres_a, dtype=float),
               np.asarray(rotations_a, dtype=float), out)
        return out

    def fit_residual(self, positions_n):
        """rms residual (A,) Å of :meth:`fit` (compiled; what the constraint checks rigidity
        with)."""
        u = np.ascontiguousarray(positions_n, dtype=float)
        return _residual(u, self._kernel_args()[0], self.rigid_positions(u), self.naggregates)

    def fitted_pose(self, positions_n):
        """(centres (A, d), rotations (A, d, d)) of :meth:`fit`, compiled; the dimension picks
        the kernels, so that a 2D scene never compiles the 3D linear algebra."""
        agg, body, rank = self._kernel_args()
        u = np.ascontiguousarray(positions_n, dtype=float)
        c, mm = _moments(u, agg, body, self.masses_n, self.naggregates)
        return c, (_rotations2(mm) if self.dim == 2 else _rotations3(mm, rank))

    def _kernel_args(self):
        if getattr(self, "_kargs", None) is None:
            self._kargs = (self.agg_n.astype(np.int64), np.ascontiguousarray(self.body_n),
                           self.rank_a.astype(np.int64))
        return self._kargs

    def subset(self, indices):
        """Bodies of the particles ``indices`` (in that order); body vectors re-centred."""
        indices = np.asarray(indices, dtype=np.intp)
        agg, _ = group(self.agg_n[indices])
        body = self.body_n[indices]
        new = RigidBodies(agg, body, self.masses_n[indices])
        shift = new.centres(body)
        return RigidBodies(agg, body - shift[agg], self.masses_n[indices])
