"""Stiff contacts between aggregates, and the curved path that keeps them intact.

A *contact* is a listed pair of particles of different aggregates whose surface gap lies in the
van der Waals well (below :attr:`RigidSystem.contact_gap`, 1.5 × the gap of the well's
minimum).  Its distance r_c(q) is a stiff coordinate (U'' ≈ 22 eV/Å² at the minimum for the
paper's parameters) while the motions that keep it — rolling and sliding about the contact — are
soft.  A straight step in rigid-body coordinates moves a contact off the sphere |r| = r_c at
second order (a tangential shift s opens it by s²/2r, 0.8 Å for s = 40 Å, which costs eV in a
well ±0.3 Å wide), so a trust region on straight steps shrinks to a few Å.  Newton's method here
takes curved steps instead (the second-order correction of SQP methods; SHAKE in constrained
molecular dynamics):

* :meth:`Contacts.project` moves the end point of a step back so that every contact distance
  has exactly its linearly predicted value r_c + J_c p (Gauss–Newton, minimum-norm corrections);
* :meth:`Contacts.curvature` gives the term that makes the quadratic model exact to second
  order along that curved path: H_path = H − Σ_c w_c ∇²r_c, with w = (J Jᵀ)⁻¹ J g the
  least-squares multipliers of the gradient (:meth:`Contacts.forces`; the Hessian of the
  Lagrangian of SQP methods).

Array names: ``_c`` contacts, ``_n`` particles, ``_a`` aggregates, ``_q`` reduced coordinates.
"""
import numpy as np
import scipy.linalg.lapack
import scipy.sparse
import scipy.sparse.linalg

from ..._jit import jit
from ..equilibrium import sparse_definite_factor
from ..jacobian import particle_jacobian, reduced_block, scatter_add
from ..linalg import cholesky_solve
from .options import NewtonOptions

#: The settings of contacts made without options (frozen: one instance serves them all).
DEFAULT_OPTIONS = NewtonOptions()


@jit
def _pair_vectors(pos_nd, i_c, j_c, offset_cd):
    """pos[j] − pos[i] + offset (nc, d), Å, in one pass (numpy's order of operations)."""
    nc, d = offset_cd.shape
    out = np.empty((nc, d))
    for c in range(nc):
        i, j = i_c[c], j_c[c]
        for m in range(d):
            out[c, m] = (pos_nd[j, m] - pos_nd[i, m]) + offset_cd[c, m]
    return out


@jit
def _offsets(x_cd, pos_nd, i_c, j_c):
    """x − (pos[j] − pos[i]) (nc, d), Å: the periodic offsets of pair vectors x."""
    nc, d = x_cd.shape
    out = np.empty((nc, d))
    for c in range(nc):
        i, j = i_c[c], j_c[c]
        for m in range(d):
            out[c, m] = x_cd[c, m] - (pos_nd[j, m] - pos_nd[i, m])
    return out


@jit
def _jacobian_rows(x_cd, i_c, j_c, arms_n, agg_n, dof_ak, length):
    """Distances (nc,), and rows of the contact Jacobian ∂r_c/∂q as (nc, 2k) column indices
    and values (−1: no coordinate)."""
    nc, d = x_cd.shape
    k = dof_ak.shape[1]
    r_c = np.empty(nc)
    cols = np.full((nc, 2 * k), -1, dtype=np.int64)
    vals = np.zeros((nc, 2 * k))
    inv_l = 1.0 / length
    for c in range(nc):
        r = 0.0
        for m in range(d):
            r += x_cd[c, m] * x_cd[c, m]
        r = np.sqrt(r)
        r_c[c] = r
        for side in range(2):
            p = j_c[c] if side == 0 else i_c[c]
            sign = 1.0 if side == 0 else -1.0
            a = agg_n[p]
            off = side * k
            for m in range(d):
                cols[c, off + m] = dof_ak[a, m]
                vals[c, off + m] = sign * x_cd[c, m] / r
            arm = arms_n[p]
            if d == 2:
                cols[c, off + 2] = dof_ak[a, 2]
                vals[c, off + 2] = sign * (arm[0] * x_cd[c, 1] - arm[1] * x_cd[c, 0]) / r * inv_l
            else:
                t0 = arm[1] * x_cd[c, 2] - arm[2] * x_cd[c, 1]
                t1 = arm[2] * x_cd[c, 0] - arm[0] * x_cd[c, 2]
                t2 = arm[0] * x_cd[c, 1] - arm[1] * x_cd[c, 0]
                cols[c, off + 3] = dof_ak[a, 3]
                cols[c, off + 4] = dof_ak[a, 4]
                cols[c, off + 5] = dof_ak[a, 5]
                vals[c, off + 3] = sign * t0 / r * inv_l
                vals[c, off + 4] = sign * t1 / r * inv_l
                vals[c, off + 5] = sign * t2 / r * inv_l
    for c in range(nc):
        for t in range(2 * k):
            if cols[c, t] < 0:
                vals[c, t] = 0.0
    return r_c, cols, vals


@jit
def _rows_dot(cols, vals, q):
    """J q for a Jacobian in row form (``cols``, ``vals`` of :func:`_jacobian_rows`)."""
    nc = cols.shape[0]
    out = np.zeros(nc)
    for c in range(nc):
        s = 0.0
        for t in range(cols.shape[1]):
            if cols[c, t] >= 0:
                s += vals[c, t] * q[cols[c, t]]
        out[c] = s
    return out


@jit
def _rows_tdot(cols, vals, y, ndof):
    """Jᵀ y for a Jacobian in row form."""
    out = np.zeros(ndof)
    for c in range(cols.shape[0]):
        for t in range(cols.shape[1]):
            if cols[c, t] >= 0:
                out[cols[c, t]] += vals[c, t] * y[c]
    return out


@jit
def _rows_normal(cols, vals, agg_cs, naggregates):
    """J Jᵀ (nc, nc) for a Jacobian in row form: row c has a block of k values on each of the
    aggregates agg_cs[c, 0] (particle j's) and agg_cs[c, 1] (particle i's), so two rows meet
    only on a shared aggregate — Σ over aggregates of their blocks' dot products."""
    nc = cols.shape[0]
    k = cols.shape[1] // 2
    count = np.zeros(naggregates + 1, dtype=np.int64)
    for c in range(nc):
        for side in range(2):
            count[agg_cs[c, side] + 1] += 1
    for a in range(naggregates):
        count[a + 1] += count[a]
    entries = np.empty(2 * nc, dtype=np.int64)  # c * 2 + side, grouped by aggregate
    fill = count[:-1].copy()
    for c in range(nc):
        for side in range(2):
            a = agg_cs[c, side]
            entries[fill[a]] = 2 * c + side
            fill[a] += 1
    out = np.zeros((nc, nc))
    for a in range(naggregates):
        for e in range(count[a], count[a + 1]):
            c, sc = entries[e] // 2, entries[e] % 2
            for f in range(count[a], count[a + 1]):
                c2, s2 = entries[f] // 2, entries[f] % 2
                dot = 0.0
                for t in range(k):
                    dot += vals[c, sc * k + t] * vals[c2, s2 * k + t]
                out[c, c2] += dot
    return out


@jit
def _curvature_coo(x_cd, i_c, j_c, arms_n, levers_n, agg_n, dof_ak, length, w_c):
    """Σ_c w_c ∇²r_c as COO triplets (duplicates to be summed): the reduced Hessian of the
    linear pair energies w_c·r_c — particle blocks (w/r)(I − n nᵀ) through the Jacobians, plus
    the curvature of the rotations (about the pivots, ``levers_n``) under the forces ∓w n."""
    nc, d = x_cd.shape
    k = dof_ak.shape[1]
    size = nc * (4 * k * k + 18)
    rows = np.empty(size, dtype=np.int64)
    cols = np.empty(size, dtype=np.int64)
    vals = np.empty(size)
    ji = np.empty((d, k))
    jj = np.empty((d, k))
    kj = np.empty((d, k))
    hk = np.empty((k, k))
    blk = np.empty((d, d))
    inv_l = 1.0 / length
    pos = 0
    for c in range(nc):
        r = 0.0
        for m in range(d):
            r += x_cd[c, m] * x_cd[c, m]
        r = np.sqrt(r)
        s = w_c[c] / r
        for m in range(d):
            for q in range(d):
                blk[m, q] = -s * x_cd[c, m] * x_cd[c, q] / (r * r)
            blk[m, m] += s
        i, j = i_c[c], j_c[c]
        particle_jacobian(arms_n[i], inv_l, d, ji)
        particle_jacobian(arms_n[j], inv_l, d, jj)
        for side in range(4):
            if side == 0:
                reduced_block(ji, blk, ji, kj, hk)
                a, b, sign = agg_n[i], agg_n[i], 1.0
            elif side == 1:
                reduced_block(jj, blk, jj, kj, hk)
                a, b, sign = agg_n[j], agg_n[j], 1.0
            elif side == 2:
                reduced_block(ji, blk, jj, kj, hk)
                a, b, sign = agg_n[i], agg_n[j], -1.0
            else:
                reduced_block(jj, blk, ji, kj, hk)
                a, b, sign = agg_n[j], agg_n[i], -1.0
            for p in range(k):
                qa = dof_ak[a, p]
                if qa < 0:
                    continue
                for q in range(k):
                    qb = dof_ak[b, q]
                    if qb >= 0:
                        rows[pos] = qa
                        cols[pos] = qb
                        vals[pos] = sign * hk[p, q]
                        pos += 1
        # the rotation curvature, as in jacobian._curvature, for f_j = −w n and f_i = +w n
        for side in range(2):
            p_n = j if side == 0 else i
            sign = -1.0 if side == 0 else 1.0
            a = agg_n[p_n]
            lev = levers_n[p_n]
            fa = 0.0
            for m in range(d):
                fa += sign * w_c[c] * x_cd[c, m] / r * lev[m]
            if d == 2:
                q = dof_ak[a, 2]
                if q >= 0:
                    rows[pos] = q
                    cols[pos] = q
                    vals[pos] = fa * inv_l * inv_l
                    pos += 1
            else:
                for m in range(3):
                    qm = dof_ak[a, 3 + m]
                    if qm < 0:
                        continue
                    for q in range(3):
                        qq = dof_ak[a, 3 + q]
                        if qq < 0:
                            continue
                        f_m = sign * w_c[c] * x_cd[c, m] / r
                        f_q = sign * w_c[c] * x_cd[c, q] / r
                        v = -0.5 * (f_q * lev[m] + f_m * lev[q])
                        if m == q:
                            v += fa
                        rows[pos] = qm
                        cols[pos] = qq
                        vals[pos] = v * inv_l * inv_l
                        pos += 1
    return rows[:pos], cols[:pos], vals[:pos]


class Contacts:
    """The contacts of a pose: the listed pairs (``i_c``, ``j_c``, periodic offsets) of
    ``system`` with a gap below ``gap`` (Å) at the pose (centres, rotations), or the listed
    pairs ``sel`` (indices into :meth:`RigidSystem.pair_vectors`).  ``options`` (a
    :class:`~.options.NewtonOptions`) sets the projection's factorisation and
    iterations."""

    def __init__(self, system, centres, rotations, gap, sel=None, options=None):
        self.system = system
        self.options = DEFAULT_OPTIONS if options is None else options
        if sel is None:
            sel = system.close_pairs(gap, centres, rotations)
        self.i_c, self.j_c, x = system.pair_vectors(centres, rotations,
                                                    np.asarray(sel, dtype=np.int64))
        # the pairs' periodic offsets, fixed: the neighbour list may be rebuilt meanwhile
        self.offset_cd = _offsets(x, system.positions(centres, rotations), self.i_c, self.j_c)
        self.gap = float(gap)
        self._start = None  # (distances, Jacobian, normal factor) where they were found
        self._agg_cs = None

    def __len__(self):
        return len(self.i_c)

    def joined(self, other):
        """The contacts of both sets (of one system, found at one pose), by their pairs and
        periodic offsets: valid whatever neighbour-list builds came between."""
        out = object.__new__(Contacts)
        out.system, out.gap, out._start = self.system, max(self.gap, other.gap), None
        out._agg_cs = None
        out.options = self.options
        out.i_c = np.concatenate([self.i_c, other.i_c])
        out.j_c = np.concatenate([self.j_c, other.j_c])
        out.offset_cd = np.concatenate([self.offset_cd, other.offset_cd])
        return out

    def _vectors(self, centres, rotations):
        return _pair_vectors(self.system.positions(centres, rotations), self.i_c, self.j_c,
                             self.offset_cd)

    def _rows(self, centres, rotations):
        """Distances (nc,) Å and the Jacobian ∂r/∂q in row form (cols, vals (nc, 2k))."""
        s = self.system
        return _jacobian_rows(self._vectors(centres, rotations), self.i_c, self.j_c,
                              s.arms(rotations), s.bodies.agg_n, s.dof_ak, s.length)

    def rows(self, centres, rotations):
        """Distances (nc,) Å and the Jacobian ∂r/∂q in row form at a pose: column indices and
        values (nc, 2k), −1 where a row has no coordinate (:meth:`tdot`)."""
        return self._rows(centres, rotations)

    def tdot(self, cols, vals, y):
        """Jᵀ y (ndof,) for a Jacobian in row form."""
        return _rows_tdot(cols, vals, np.asarray(y, float), self.system.ndof)

    def jacobian(self, centres, rotations):
        """Contact distances (nc,) Å and their Jacobian ∂r/∂q (CSR, nc × ndof) at a pose."""
        r, cols, vals = self._rows(centres, rotations)
        keep = cols >= 0
        rows = np.broadcast_to(np.arange(len(r))[:, None], cols.shape)
        jac = scipy.sparse.csr_matrix((vals[keep], (rows[keep], cols[keep])),
                                      shape=(len(r), self.system.ndof))
        return r, jac

    def _normal_factor(self, cols, vals):
        """Cholesky factor of J Jᵀ + εI, ε a relative 1e-10 (redundant contacts make J Jᵀ
        singular); a pseudo-inverse when that fails.  Beyond ``options.sparse_contacts``
        contacts a sparse factorisation (two rows meet only on a shared aggregate)."""
        s = self.system
        agg = s.bodies.agg_n
        nc = len(cols)
        if nc > self.options.sparse_contacts:
            keep = cols >= 0
            rows = np.broadcast_to(np.arange(nc)[:, None], cols.shape)
            jac = scipy.sparse.csr_matrix((vals[keep], (rows[keep], cols[keep])),
                                          shape=(nc, s.ndof))
            a = (jac @ jac.T).tocsc()
            eps = 1e-10 * max(a.diagonal().sum() / nc, 1e-300)
            lu = sparse_definite_factor((a + eps * scipy.sparse.identity(nc)).tocsc())
            if lu is not None:
                return lu
            a = a.toarray()
            a[np.diag_indices_from(a)] += eps
        else:
            if self._agg_cs is None:  # (the aggregates of each row's two sides)
                self._agg_cs = np.stack([agg[self.j_c], agg[self.i_c]], axis=1)
            a = _rows_normal(cols, vals, self._agg_cs, s.bodies.naggregates)
            a.flat[::nc + 1] += 1e-10 * max(np.trace(a) / max(nc, 1), 1e-300)
        # (scipy.linalg.cho_factor's call to LAPACK, without its wrapper: (c, lower) as it gives)
        c, info = scipy.linalg.lapack.dpotrf(a, lower=0, clean=0)
        if info == 0:
            return c, False
        return np.linalg.pinv(a, hermitian=True)

    def _krylov_solve(self, cols, vals, start_factor, rhs):
        """(J Jᵀ + εI)⁻¹ rhs for the iterate's rows by conjugate gradients (scipy's ``cg``),
        preconditioned by the start's factor, to ``options.krylov_rtol`` relative; what it
        reaches in ``options.krylov_iterations`` otherwise (the next iterate's residual judges
        it).  Its error in the J Jᵀ-norm is the correction's error ‖Jᵀ(y − y*)‖."""
        nc, ndof = len(cols), self.system.ndof
        eps = 1e-10 * max(float(np.einsum("ij,ij->", vals, vals)) / max(nc, 1), 1e-300)
        normal = scipy.sparse.linalg.LinearOperator(
            (nc, nc), matvec=lambda y: _rows_dot(cols, vals, _rows_tdot(cols, vals, y, ndof))
            + eps * y, dtype=float)
        pre = scipy.sparse.linalg.LinearOperator((nc, nc), matvec=start_factor.solve,
                                                 dtype=float)
        y, _ = scipy.sparse.linalg.cg(normal, rhs, rtol=self.options.krylov_rtol, atol=0.0,
                                      maxiter=self.options.krylov_iterations, M=pre)
        return y

    @staticmethod
    def _solve(factor, rhs):
        if isinstance(factor, tuple):  # (c, lower) of scipy.linalg.cho_factor
            return cholesky_solve(factor[0], np.asarray(rhs, dtype=float), factor[1])
        if isinstance(factor, scipy.sparse.linalg.SuperLU):
            return factor.solve(np.asarray(rhs, dtype=float))
        return factor @ rhs

    def _start_state(self, start):
        if self._start is None:
            r0, cols, vals = self._rows(*start)
            self._start = (r0, cols, vals, self._normal_factor(cols, vals))
        return self._start

    def forces(self, gradient):
        """w (nc,), eV/Å: the weights of the model's curvature term at the pose the contacts
        were found at — the least-squares multipliers w = (J Jᵀ + εI)⁻¹ J g of the gradient,
        with the same regularised normal matrix as :meth:`project`.

        Why this form: the projection removes the part of the straight step's second-order
        length change e that J can reach, P e (P the projector onto J's range); the energy it
        changes by is gᵀδ = −wᵀ e, so H_path = H − Σ w_c ∇²r_c with exactly these w.  What it
        cannot reach — combinations of nearly redundant contacts (J Jᵀ near-singular) — stays
        on the path, and its energy U'ᵀ(I − P) e is already in H.  (The form
        U' + (J Jᵀ + εI)⁻¹ J (g − Jᵀ U') equals this one for an invertible J Jᵀ but keeps U''s
        component along those near-redundant combinations: that model misses up to 40 % of
        the energy change of a 1 Å step on a 3D start with 275 contacts, and its trust region
        creeps along slides at 0.5 Å for thousands of steps.)"""
        s = self.system
        r0, cols, vals, factor = self._start_state((s.centres, s.rotations))
        return self._solve(factor, _rows_dot(cols, vals, np.asarray(gradient, float)))

    def curvature(self, weights, out=None):
        """Σ_c w_c ∇²r_c at the current pose of the system, eV/Å²: added into the dense
        ``out`` (ndof, ndof) if given, else returned as a CSR matrix."""
        s = self.system
        x = self._vectors(s.centres, s.rotations)
        arms = s.arms()
        levers = arms - s.pivots[s.bodies.agg_n]
        rows, cols, vals = _curvature_coo(x, self.i_c, self.j_c, arms, levers, s.bodies.agg_n,
                                          s.dof_ak, s.length, np.asarray(weights, float))
        if out is not None:
            scatter_add(out, rows, cols, vals)
            return out
        return scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(s.ndof, s.ndof)).tocsr()

    def project(self, start, step, pose):
        """Move ``pose`` (centres, rotations), reached by ``step`` from the pose ``start``
        (where the contacts were found), until every contact distance equals its linear
        prediction r_c(start) + J_c step, or as close as Gauss–Newton gets (least squares,
        where loops of contacts overconstrain them).  Returns the closest pose found,
        (centres, rotations, largest residual Å)."""
        s = self.system
        r0, cols0, vals0, factor = self._start_state(start)
        target = r0 + _rows_dot(cols0, vals0, np.asarray(step, float))
        centres, rotations = pose
        best = (np.inf, centres, rotations)
        last, fresh = np.inf, False
        sparse = isinstance(factor, scipy.sparse.linalg.SuperLU)
        opt = self.options
        for it in range(3 * opt.project_iterations if sparse else opt.project_iterations):
            r, cols, vals = self._rows(centres, rotations)
            res = r - target
            worst = float(np.abs(res).max(initial=0.0))
            if worst < best[0]:
                best = (worst, centres, rotations)
            # converged; or a least-squares point: overconstrained loops of contacts cannot
            # all keep their linear prediction beyond first order (judged after a
            # Gauss–Newton correction at the iterate, not the first one)
            if worst <= opt.project_tolerance or (it >= 2 and fresh and not worst < 0.5 * last):
                break
            # the first correction reuses the start's normal matrix (a chord step); the later
            # ones are Gauss–Newton corrections at the iterate: a dense factorisation, or
            # conjugate gradients preconditioned by the start's sparse factor (a sparse
            # factorisation costs ~10 ms at 1 200 contacts, a preconditioned solve ~1 ms)
            fresh = it > 0
            last = worst
            if fresh and sparse:
                y = self._krylov_solve(cols, vals, factor, res)
            else:
                if fresh:
                    factor = self._normal_factor(cols, vals)
                y = self._solve(factor, res)
            delta = -_rows_tdot(cols, vals, y, s.ndof)
            centres, rotations = s.moved(delta, centres, rotations, pivots=False)
        return best[1], best[2], best[0]
