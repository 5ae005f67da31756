"""Gradient and Hessian of the energy in rigid-body coordinates (numba), d = 2 or 3.

Coordinates of aggregate a, measured from the current pose: centre displacement δc (Å) and a
rotation scaled by a length L (Å): q_rot = L·θ (2D) or L·φ (3D rotation vector), so every
component of the gradient is in eV/Å (force, and torque / L).  With arms a_n = r_n − c_a and
particle forces f_n (eV/Å):

* gradient: g_c = −Σ f_n,  g_rot = −(Σ a_n × f_n) / L;
* Hessian: Jᵀ H J with J_n = [I | ∂r_n/∂q_rot] (2D: (−a_y, a_x)/L; 3D: e_k × a_n / L), plus
  the curvature of the rotation at q_rot = 0: 2D  Σ f_n·a_n / L²;  3D  −Σ [½(f aᵀ + a fᵀ) −
  (f·a) I] / L².

The particle Hessian comes as the calculator's BSR blocks (3 × 3, atom order).  ``dof_ak`` maps
each aggregate's k = d + (1 | 3) coordinates to positions in the reduced vector (−1: removed,
e.g. the rotation of a single particle).
"""
import numpy as np

from .._jit import jit


@jit
def particle_jacobian(a, inv_l, d, jac):
    """J (d × k) of a particle with arm ``a`` into ``jac``."""
    k = jac.shape[1]
    for r in range(d):
        for c in range(k):
            jac[r, c] = 0.0
        jac[r, r] = 1.0
    if d == 2:
        jac[0, 2] = -a[1] * inv_l
        jac[1, 2] = a[0] * inv_l
    else:
        # e_x × a = (0, −a_z, a_y), e_y × a = (a_z, 0, −a_x), e_z × a = (−a_y, a_x, 0)
        jac[1, 3] = -a[2] * inv_l
        jac[2, 3] = a[1] * inv_l
        jac[0, 4] = a[2] * inv_l
        jac[2, 4] = -a[0] * inv_l
        jac[0, 5] = -a[1] * inv_l
        jac[1, 5] = a[0] * inv_l


@jit
def rigid_gradient(forces_n, arms_n, agg_n, dof_ak, length, ndof):
    """Reduced gradient (ndof,), eV/Å."""
    n, d = forces_n.shape
    g = np.zeros(ndof)
    inv_l = 1.0 / length
    for i in range(n):
        a = agg_n[i]
        f = forces_n[i]
        r = arms_n[i]
        for c in range(d):
            if dof_ak[a, c] >= 0:
                g[dof_ak[a, c]] -= f[c]
        if d == 2:
            if dof_ak[a, 2] >= 0:
                g[dof_ak[a, 2]] -= (r[0] * f[1] - r[1] * f[0]) * inv_l
        else:
            t0 = r[1] * f[2] - r[2] * f[1]
            t1 = r[2] * f[0] - r[0] * f[2]
            t2 = r[0] * f[1] - r[1] * f[0]
            if dof_ak[a, 3] >= 0:
                g[dof_ak[a, 3]] -= t0 * inv_l
            if dof_ak[a, 4] >= 0:
                g[dof_ak[a, 4]] -= t1 * inv_l
            if dof_ak[a, 5] >= 0:
                g[dof_ak[a, 5]] -= t2 * inv_l
    return g


@jit
def _curvature(forces_n, arms_n, agg_n, dof_ak, length, out_rows, out_cols, out_vals, pos):
    """Rotation curvature entries appended to COO arrays from ``pos``; returns the new end."""
    n, d = forces_n.shape
    inv_l2 = 1.0 / (length * length)
    for i in range(n):
        a = agg_n[i]
        f = forces_n[i]
        r = arms_n[i]
        fa = 0.0
        for c in range(d):
            fa += f[c] * r[c]
        if d == 2:
            q = dof_ak[a, 2]
            if q >= 0:
                out_rows[pos] = q
                out_cols[pos] = q
                out_vals[pos] = fa * inv_l2
                pos += 1
        else:
            for k in range(3):
                qk = dof_ak[a, 3 + k]
                if qk < 0:
                    continue
                for m in range(3):
                    qm = dof_ak[a, 3 + m]
                    if qm < 0:
                        continue
                    v = -0.5 * (f[m] * r[k] + f[k] * r[m])
                    if k == m:
                        v += fa
                    out_rows[pos] = qk
                    out_cols[pos] = qm
                    out_vals[pos] = v * inv_l2
                    pos += 1
    return pos


@jit(inline="always")
def _left(ji, m, out):
    """out (k × k) = J_iᵀ m for m (d × k)."""
    d, k = ji.shape
    for p in range(k):
        for c in range(k):
            s = 0.0
            for r in range(d):
                s += ji[r, p] * m[r, c]
            out[p, c] = s


@jit
def reduced_block(ji, blk, jm, kj, out):
    """out (k × k) = J_iᵀ K J_m for one d × d particle block K."""
    d, k = ji.shape
    for r in range(d):
        for c in range(k):
            s = 0.0
            for t in range(d):
                s += blk[r, t] * jm[t, c]
            kj[r, c] = s
    _left(ji, kj, out)


@jit
def rigid_hessian_coo(indptr, indices, blocks, arms_n, agg_n, dof_ak, length, forces_n,
                      with_curvature, levers_n):
    """Jᵀ H J (and the rotation curvature) as COO triplets (duplicates to be summed).  The
    particle blocks' k × k images are summed per pair of aggregates first: a strain step's
    bonds give 170 000 particle blocks on 2 500 aggregates, and scipy's COO → CSR conversion
    of their 1.5 million triplets cost more than the reduction itself."""
    n, d = arms_n.shape
    k = dof_ak.shape[1]
    nb = indices.shape[0]
    ji = np.empty((d, k))
    jm = np.empty((d, k))
    kj = np.empty((d, k))
    hk = np.empty((nb, k, k))
    agg_b = np.empty((nb, 2), dtype=np.int64)
    inv_l = 1.0 / length
    for i in range(n):
        particle_jacobian(arms_n[i], inv_l, d, ji)
        for b in range(indptr[i], indptr[i + 1]):
            m = indices[b]
            particle_jacobian(arms_n[m], inv_l, d, jm)
            reduced_block(ji, blocks[b], jm, kj, hk[b])
            agg_b[b, 0], agg_b[b, 1] = agg_n[i], agg_n[m]
    pairs, summed = _summed_blocks(agg_b, hk, dof_ak.shape[0])
    size = pairs.shape[0] * k * k + (n * 9 if with_curvature else 0)
    rows = np.empty(size, dtype=np.int64)
    cols = np.empty(size, dtype=np.int64)
    vals = np.empty(size)
    pos = 0
    for t in range(pairs.shape[0]):
        pos = _emit(rows, cols, vals, pos, dof_ak[pairs[t, 0]], dof_ak[pairs[t, 1]], summed[t],
                    1.0, False)
    if with_curvature:
        pos = _curvature(forces_n, levers_n, agg_n, dof_ak, length, rows, cols, vals, pos)
    return rows[:pos], cols[:pos], vals[:pos]


@jit
def _summed_blocks(agg_b, blocks, naggregates):
    """The k × k ``blocks`` at the (ordered) aggregate pairs ``agg_b`` (nb, 2), summed per
    pair: (pairs (m, 2), blocks (m, k, k)), by row aggregate and then first appearance."""
    nb = blocks.shape[0]
    start = np.zeros(naggregates + 1, dtype=np.int64)
    for t in range(nb):
        start[agg_b[t, 0] + 1] += 1
    for a in range(naggregates):
        start[a + 1] += start[a]
    order = np.empty(nb, dtype=np.int64)
    fill = start[:-1].copy()
    for t in range(nb):
        a = agg_b[t, 0]
        order[fill[a]] = t
        fill[a] += 1
    slot = np.full(naggregates, -1, dtype=np.int64)
    pairs = np.empty((nb, 2), dtype=np.int64)
    out = np.empty_like(blocks)
    m = 0
    for a in range(naggregates):
        first = m
        for s in range(start[a], start[a + 1]):
            t = order[s]
            b = agg_b[t, 1]
            j = slot[b]
            if j < 0:
                slot[b] = m
                pairs[m, 0], pairs[m, 1] = a, b
                out[m] = blocks[t]
                m += 1
            else:
                out[j] += blocks[t]
        for j in range(first, m):
            slot[pairs[j, 1]] = -1
    return pairs[:m], out[:m]


@jit(inline="always")
def _block_2d(k00, k01, k10, k11, ui0, ui1, um0, um1, blk):
    """J_iᵀ K J_m for 2D, J = [I | u], u = (−a_y, a_x)/L: [[K, K u_m], [u_iᵀK, u_iᵀK u_m]]."""
    ku0 = k00 * um0 + k01 * um1
    ku1 = k10 * um0 + k11 * um1
    blk[0, 0] = k00
    blk[0, 1] = k01
    blk[0, 2] = ku0
    blk[1, 0] = k10
    blk[1, 1] = k11
    blk[1, 2] = ku1
    blk[2, 0] = ui0 * k00 + ui1 * k10
    blk[2, 1] = ui0 * k01 + ui1 * k11
    blk[2, 2] = ui0 * ku0 + ui1 * ku1


@jit(inline="always")
def _scatter_block(out, qa, qb, blk, sign, mirror):
    """out[qa, qb] += sign·blk (and its transpose at [qb, qa] with ``mirror``), skipping
    missing coordinates (−1)."""
    k = blk.shape[0]
    for p in range(k):
        r = qa[p]
        if r < 0:
            continue
        for c in range(k):
            col = qb[c]
            if col >= 0:
                out[r, col] += sign * blk[p, c]
                if mirror:
                    out[col, r] += sign * blk[p, c]


@jit
def _rigid_hessian_dense_2d(indptr, indices, blocks, arms_n, agg_n, dof_ak, length, out):
    """2D Jᵀ H J into ``out``: with J = [I | u], u = (−a_y, a_x)/L, a block is
    [[K, K u_m], [u_iᵀ K, u_iᵀ K u_m]] — written out, 3× fewer operations than the general
    product."""
    n = arms_n.shape[0]
    inv_l = 1.0 / length
    blk = np.empty((3, 3))
    for i in range(n):
        ai = agg_n[i]
        ui0 = -arms_n[i, 1] * inv_l
        ui1 = arms_n[i, 0] * inv_l
        for b in range(indptr[i], indptr[i + 1]):
            m = indices[b]
            if m < i:
                continue
            am = agg_n[m]
            um0 = -arms_n[m, 1] * inv_l
            um1 = arms_n[m, 0] * inv_l
            _block_2d(blocks[b, 0, 0], blocks[b, 0, 1], blocks[b, 1, 0], blocks[b, 1, 1],
                      ui0, ui1, um0, um1, blk)
            _scatter_block(out, dof_ak[ai], dof_ak[am], blk, 1.0, m != i)


@jit
def rigid_hessian_dense(indptr, indices, blocks, arms_n, agg_n, dof_ak, length, forces_n,
                        with_curvature, out, levers_n):
    """Jᵀ H J (plus the rotation curvature) added into the dense (ndof, ndof) array ``out``.
    Uses the symmetry of H: each pair block once, its transpose added alongside."""
    n, d = arms_n.shape
    k = dof_ak.shape[1]
    if d == 2:
        _rigid_hessian_dense_2d(indptr, indices, blocks, arms_n, agg_n, dof_ak, length, out)
        n = 0  # the general loop below is skipped
    jac = np.empty((n, d, k))
    inv_l = 1.0 / length
    for i in range(n):
        particle_jacobian(arms_n[i], inv_l, d, jac[i])
    kj = np.empty((d, k))
    hk = np.empty((k, k))
    for i in range(n):
        ai = agg_n[i]
        for b in range(indptr[i], indptr[i + 1]):
            m = indices[b]
            if m < i:
                continue
            am = agg_n[m]
            reduced_block(jac[i], blocks[b], jac[m], kj, hk)
            for p in range(k):
                qp = dof_ak[ai, p]
                if qp < 0:
                    continue
                for c in range(k):
                    qc = dof_ak[am, c]
                    if qc >= 0:
                        out[qp, qc] += hk[p, c]
                        if m != i:
                            out[qc, qp] += hk[p, c]
    if with_curvature:
        rigid_curvature_dense(forces_n, levers_n, agg_n, dof_ak, length, out)



@jit
def _rigid_hessian_pairs_2d(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n, agg_n, dof_ak,
                            length, out):
    """2D :func:`rigid_hessian_pairs` written out: with J = [I | u], u = (−a_y, a_x)/L,
    J_iᵀKJ_m = [[K, K u_m], [u_iᵀK, u_iᵀK u_m]]."""
    n = w_nc.shape[0]
    inv_l = 1.0 / length
    b = np.empty((3, 3))
    for i in range(n):
        ai = agg_n[i]
        ui0 = -arms_n[i, 1] * inv_l
        ui1 = arms_n[i, 0] * inv_l
        for q in range(indptr[i], indptr[i + 1]):
            g = values[q, 0, 0]
            h = values[q, 0, 1]
            if g == 0.0 and h == 0.0:
                continue
            j = j_p[q]
            s = sid_p[q]
            x0 = w_nc[j, 0] + shift_sc[s, 0] - w_nc[i, 0]
            x1 = w_nc[j, 1] + shift_sc[s, 1] - w_nc[i, 1]
            a = (h - g) / (x0 * x0 + x1 * x1)
            k00 = a * x0 * x0 + g
            k01 = a * x0 * x1
            k11 = a * x1 * x1 + g
            aj = agg_n[j]
            uj0 = -arms_n[j, 1] * inv_l
            uj1 = arms_n[j, 0] * inv_l
            qa, qb = dof_ak[ai], dof_ak[aj]
            _block_2d(k00, k01, k01, k11, ui0, ui1, ui0, ui1, b)  # +J_iᵀ K J_i
            _scatter_block(out, qa, qa, b, 1.0, False)
            _block_2d(k00, k01, k01, k11, uj0, uj1, uj0, uj1, b)  # +J_jᵀ K J_j
            _scatter_block(out, qb, qb, b, 1.0, False)
            _block_2d(k00, k01, k01, k11, ui0, ui1, uj0, uj1, b)  # −J_iᵀ K J_j, and its transpose
            _scatter_block(out, qa, qb, b, -1.0, True)


@jit
def rigid_hessian_pairs(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n, agg_n, dof_ak,
                        length, out):
    """Jᵀ H J of a pair energy into the dense ``out``, straight from its pairs: pair q joins i
    and the image of j_p[q] at w_j + shift_sc[sid_p[q]] − w_i, with ``values[q, 0]`` = U'/r
    and ``values[q, 1]`` = U'' (both 0: beyond the cutoff).  The pair block
    K = (U'' − U'/r) n⊗n + U'/r I enters as +J_iᵀKJ_i, +J_jᵀKJ_j, −J_iᵀKJ_j and its transpose
    — the same sum as the particle Hessian's reduction, without building it.

    3D: the diagonal terms are summed per particle first (S_n = Σ K over its pairs, then one
    J_nᵀ S_n J_n per particle), and the cross terms per run of partners in one aggregate
    (J_iᵀ Σ_j K J_j, with K J_j = [K | K B_j] for J = [I | B]): ~40 multiply-adds a pair
    instead of ~500 (10 000 particles at 10 %, 188 000 pairs and 1 200 coordinates: 21 ms,
    against 63 ms for the per-pair form)."""
    n, d = w_nc.shape
    if d == 2:
        _rigid_hessian_pairs_2d(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n, agg_n,
                                dof_ak, length, out)
        return
    blocks, agg_b, ncross = _pair_blocks(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n,
                                         agg_n, dof_ak, length)
    for t in range(blocks.shape[0]):
        cross = t < ncross
        _scatter_block(out, dof_ak[agg_b[t, 0]], dof_ak[agg_b[t, 1]], blocks[t],
                       -1.0 if cross else 1.0, cross)


@jit
def _pair_blocks(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n, agg_n, dof_ak, length):
    """The k × k blocks of Jᵀ H J of a pair energy (see :func:`rigid_hessian_pairs`), summed
    as far as the pairs allow: first one cross block J_iᵀ Σ_j K J_j per run of particle i's
    partners in one aggregate (to be subtracted at (agg(i), agg(j)) and mirrored), then one
    diagonal block J_nᵀ S_n J_n per particle (S_n = Σ K over its pairs, added at (agg(n),
    agg(n))).  Returns (blocks (nb, k, k), their aggregates (nb, 2), number of cross blocks)."""
    n, d = w_nc.shape
    k = dof_ak.shape[1]
    inv_l = 1.0 / length
    runs = 0
    for i in range(n):
        run = -1
        for q in range(indptr[i], indptr[i + 1]):
            if values[q, 0, 0] == 0.0 and values[q, 0, 1] == 0.0:
                continue
            b = agg_n[j_p[q]]
            if b != run:
                runs += 1
                run = b
    blocks = np.empty((runs + n, k, k))
    agg_b = np.empty((runs + n, 2), dtype=np.int64)
    jac = np.empty((n, d, k))
    for i in range(n):
        particle_jacobian(arms_n[i], inv_l, d, jac[i])
    s_n = np.zeros((n, d, d))
    x = np.empty(d)
    blk = np.empty((d, d))
    m_run = np.zeros((d, k))
    kj = np.empty((d, k))
    nb = 0
    for i in range(n):
        ai = agg_n[i]
        run = -1
        for q in range(indptr[i], indptr[i + 1]):
            g = values[q, 0, 0]
            h = values[q, 0, 1]
            if g == 0.0 and h == 0.0:
                continue
            j = j_p[q]
            r2 = 0.0
            for c in range(d):
                x[c] = w_nc[j, c] + shift_sc[sid_p[q], c] - w_nc[i, c]
                r2 += x[c] * x[c]
            a = (h - g) / r2
            for c in range(d):
                for e in range(d):
                    blk[c, e] = a * x[c] * x[e]
                blk[c, c] += g
            for c in range(d):
                for e in range(d):
                    s_n[i, c, e] += blk[c, e]
                    s_n[j, c, e] += blk[c, e]
            b = agg_n[j]
            if b != run:
                if run >= 0:
                    _left(jac[i], m_run, blocks[nb])
                    agg_b[nb, 0], agg_b[nb, 1] = ai, run
                    nb += 1
                run = b
                m_run[:] = 0.0
            jj = jac[j]
            for c in range(d):
                for e in range(d):
                    m_run[c, e] += blk[c, e]
                for e in range(d, k):
                    t = 0.0
                    for f in range(d):
                        t += blk[c, f] * jj[f, e]
                    m_run[c, e] += t
        if run >= 0:
            _left(jac[i], m_run, blocks[nb])
            agg_b[nb, 0], agg_b[nb, 1] = ai, run
            nb += 1
    for i in range(n):
        reduced_block(jac[i], s_n[i], jac[i], kj, blocks[runs + i])
        agg_b[runs + i, 0] = agg_b[runs + i, 1] = agg_n[i]
    return blocks, agg_b, runs


@jit
def rigid_hessian_pairs_coo(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n, agg_n, dof_ak,
                            length):
    """:func:`rigid_hessian_pairs` as COO triplets (rows, cols, vals; duplicates to be
    summed), for the sparse reduced Hessian: the blocks of :func:`_pair_blocks`, O(pairs)
    work and O((runs + particles) · k²) memory, without the particle Hessian."""
    blocks, agg_b, ncross = _pair_blocks(w_nc, indptr, j_p, sid_p, shift_sc, values, arms_n,
                                         agg_n, dof_ak, length)
    k = dof_ak.shape[1]
    na = dof_ak.shape[0]
    # (summed per pair of aggregates first: fewer triplets for scipy's COO → CSR)
    cross_b, cross = _summed_blocks(agg_b[:ncross], blocks[:ncross], na)
    diag_b, diag = _summed_blocks(agg_b[ncross:], blocks[ncross:], na)
    size = (2 * cross.shape[0] + diag.shape[0]) * k * k
    rows = np.empty(size, dtype=np.int64)
    cols = np.empty(size, dtype=np.int64)
    vals = np.empty(size)
    pos = 0
    for t in range(cross.shape[0]):
        pos = _emit(rows, cols, vals, pos, dof_ak[cross_b[t, 0]], dof_ak[cross_b[t, 1]],
                    cross[t], -1.0, True)
    for t in range(diag.shape[0]):
        pos = _emit(rows, cols, vals, pos, dof_ak[diag_b[t, 0]], dof_ak[diag_b[t, 1]], diag[t],
                    1.0, False)
    return rows[:pos], cols[:pos], vals[:pos]


@jit(inline="always")
def _emit(rows, cols, vals, pos, qa, qb, blk, sign, mirror):
    """COO form of :func:`_scatter_block`: appends from ``pos``, returns the new end."""
    k = blk.shape[0]
    for p in range(k):
        r = qa[p]
        if r < 0:
            continue
        for c in range(k):
            col = qb[c]
            if col >= 0:
                rows[pos] = r
                cols[pos] = col
                vals[pos] = sign * blk[p, c]
                pos += 1
                if mirror:
                    rows[pos] = col
                    cols[pos] = r
                    vals[pos] = sign * blk[p, c]
                    pos += 1
    return pos


@jit
def rigid_curvature_coo(forces_n, levers_n, agg_n, dof_ak, length):
    """The rotation curvature alone (see :func:`rigid_hessian_dense`) as COO triplets."""
    n = levers_n.shape[0]
    rows = np.empty(n * 9, dtype=np.int64)
    cols = np.empty(n * 9, dtype=np.int64)
    vals = np.empty(n * 9)
    end = _curvature(forces_n, levers_n, agg_n, dof_ak, length, rows, cols, vals, 0)
    return rows[:end], cols[:end], vals[:end]


@jit
def rigid_curvature_dense(forces_n, levers_n, agg_n, dof_ak, length, out):
    """The rotation curvature alone (see :func:`rigid_hessian_dense`) added into ``out``."""
    scatter_add(out, *rigid_curvature_coo(forces_n, levers_n, agg_n, dof_ak, length))


@jit
def scatter_add(out, rows, cols, vals):
    """out[rows[t], cols[t]] += vals[t] for COO triplets (duplicates add up)."""
    for t in range(rows.shape[0]):
        out[rows[t], cols[t]] += vals[t]
