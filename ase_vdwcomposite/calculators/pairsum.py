"""Bulk loops over a pair list (numba): energy, forces, virial and Hessian blocks.

The pair math is the single-pair kernel of :mod:`ase_vdwcomposite.potentials.everaers`
truncated by :mod:`ase_vdwcomposite.potentials.cutoff`, so bulk, Hessian and single-pair values
agree (to rounding: vector and scalar code may contract different FMAs).  Pairs are processed in
chunks: a first pass computes separations and sorts the pairs into three classes,

* FAR: r ≥ max(4R, r_rep): attraction only, one branch-free formula of r²;
* MID: 4R ≤ r < r_rep, r ≤ 10R: attraction plus the partial-fraction repulsion, branch-free;
* the rest (near contact, tail repulsion series), evaluated one by one with the full kernel,

the first two in loops that vectorise; a last pass accumulates forces, virial and Hessian.
"""
import numpy as np

from .._jit import jit
from ..potentials.cutoff import C_RC, C_RON, C_SHIFT, apply_cutoff, switched
from ..potentials.everaers import (P_KATT, P_KREP, P_RADIUS, P_RFAR2, P_RREP2, P_RSERIES,
                                   _inverses, _repulsion_direct, everaers_pair, far_attraction)

CHUNK = 512


@jit(inline="always")
def vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, rep, switch):
    """U, U'/r, U'' of nv FAR (``rep`` False) or MID (``rep`` True) pairs; ``rep`` and
    ``switch`` are literals at every call, so each loop is branch-free."""
    for m in range(nv):
        a, b, e = far_attraction(r2[m], R, katt, 2)
        if rep or switch:
            r = np.sqrt(r2[m])
        if rep:
            ih, ip, ir = _inverses(r, R)
            ar, br, er = _repulsion_direct(R, krep, ih, ip, ir, 2)
            a += ar
            b += br
            e += er
        a -= shift
        if switch:
            a, b, e = switched(r, a, b, e, r_on, width)
        u[m] = a
        g[m] = b
        h[m] = e

@jit(inline="always")
def accumulate(d, ne, ei, ej, eq, dv, r2, u, g, h, forces, virial, order, want_virial,
               want_hessian, slot_ij, slot_ji, slot_d, hdata):
    energy = 0.0
    for m in range(ne):
        energy += u[m]
    if order >= 1:
        for m in range(ne):
            i, j, gm = ei[m], ej[m], g[m]
            for k in range(d):
                f = gm * dv[m, k]
                forces[i, k] += f
                forces[j, k] -= f
    if want_virial:
        for m in range(ne):
            gm = g[m]
            for k in range(d):
                for l in range(d):
                    virial[k, l] += gm * dv[m, k] * dv[m, l]
    if want_hessian:
        # K = U'' n⊗n + (U'/r)(I − n⊗n); H_ii += K, H_jj += K, H_ij −= K, H_ji −= K
        for m in range(ne):
            i, j, q, gm = ei[m], ej[m], eq[m], g[m]
            a = (h[m] - gm) / r2[m]
            si, sj, sd_i, sd_j = slot_ij[q], slot_ji[q], slot_d[i], slot_d[j]
            for k in range(d):
                for l in range(d):
                    kk = a * dv[m, k] * dv[m, l]
                    if k == l:
                        kk += gm
                    hdata[si, k, l] -= kk
                    hdata[sj, k, l] -= kk
                    hdata[sd_i, k, l] += kk
                    hdata[sd_j, k, l] += kk
    return energy

@jit(inline="always")
def flush(d, cls, nb, bi, bj, bq, bd, br2, bu, bg, bh, p, c, korder, order, want_virial,
          want_hessian, forces, virial, slot_ij, slot_ji, slot_d, hdata, over, over_r2):
    """Evaluate and accumulate the buffered pairs of class ``cls``; overlapping pairs are
    counted in over[0] (the closest, at r² = over_r2[0], in over[1]) and dropped."""
    ne = nb[cls]
    R = p[P_RADIUS]
    katt = p[P_KATT]
    krep = p[P_KREP]
    shift = c[C_SHIFT]
    r_on = c[C_RON]
    width = c[C_RC] - c[C_RON]
    sw = width > 0.0
    if cls == 0:
        if sw:
            vector_values(ne, br2[0], bu[0], bg[0], bh[0], R, katt, krep, shift, r_on,
                          width, False, True)
        else:
            vector_values(ne, br2[0], bu[0], bg[0], bh[0], R, katt, krep, shift, r_on,
                          width, False, False)
    elif cls == 1:
        if sw:
            vector_values(ne, br2[1], bu[1], bg[1], bh[1], R, katt, krep, shift, r_on,
                          width, True, True)
        else:
            vector_values(ne, br2[1], bu[1], bg[1], bh[1], R, katt, krep, shift, r_on,
                          width, True, False)
    else:
        kept = 0
        for m in range(ne):
            r2 = br2[2, m]
            u, g, h = everaers_pair(r2, -1.0, p, korder)  # g = U'(r)/r
            if u == np.inf:  # r <= 2R
                if r2 < over_r2[0]:
                    over_r2[0] = r2
                    over[1] = bq[2, m]
                over[0] += 1
                continue
            u, g, h = apply_cutoff(r2, -1.0, u, g, h, c)
            bi[2, kept] = bi[2, m]
            bj[2, kept] = bj[2, m]
            bq[2, kept] = bq[2, m]
            br2[2, kept] = r2
            for k in range(d):
                bd[2, kept, k] = bd[2, m, k]
            bu[2, kept] = u
            bg[2, kept] = g
            bh[2, kept] = h
            kept += 1
        ne = kept
    nb[cls] = 0
    return accumulate(d, ne, bi[cls], bj[cls], bq[cls], bd[cls], br2[cls], bu[cls], bg[cls],
                      bh[cls], forces, virial, order, want_virial, want_hessian, slot_ij,
                      slot_ji, slot_d, hdata)

def _make_everaers_sum(d):
    @jit
    def everaers_sum(pos, indptr, j_p, sid_p, shift_sc, p, c, order, want_virial,
                     want_hessian, slot_ij, slot_ji, slot_d, hdata):
        """Sum the truncated Everaers potential over the pairs.

        ``pos`` (N, d) Å, wrapped as the neighbour list's ``wrap_nc`` says; pair q (CSR:
        ``indptr[i]:indptr[i+1]`` for atom i) joins i and the image j_p[q] +
        shift_sc[sid_p[q]] (Å).  ``order`` 0: energy only, 1: + forces.  With ``want_hessian``
        the (d × d) pair blocks are added into ``hdata`` (nblocks, 3, 3) at the slots of the
        Hessian pattern.

        Returns (energy eV, forces (N, d) eV/Å, virial (d, d) eV = Σ U'(r) D⊗D / r,
        overlap pair index (−1 if none: otherwise the pair of smallest centre distance ≤ 2R),
        number of overlapping pairs).
        """
        n = pos.shape[0]
        rc2 = c[C_RC] * c[C_RC]
        far2 = max(p[P_RFAR2], p[P_RREP2])
        mid_lo2 = p[P_RFAR2]
        mid_hi2 = min(p[P_RREP2], p[P_RSERIES] * p[P_RSERIES])
        korder = 2 if want_hessian else (1 if (order >= 1 or want_virial) else 0)
        energy = 0.0
        forces = np.zeros((n, d))
        virial = np.zeros((d, d))
        over = np.array([0, -1])  # number of overlapping pairs, the closest one
        over_r2 = np.array([np.inf])
        # chunk buffers of the classes FAR (0), MID (1), the rest (2), beyond the cutoff (3)
        bi = np.empty((4, CHUNK), np.int64)
        bj = np.empty((4, CHUNK), np.int64)
        bq = np.empty((4, CHUNK), np.int64)
        bd = np.empty((4, CHUNK, d))
        br2 = np.empty((4, CHUNK))
        bu = np.zeros((3, CHUNK))
        bg = np.zeros((3, CHUNK))
        bh = np.zeros((3, CHUNK))
        nb = np.zeros(4, np.int64)
        dv = np.empty(d)
        for i in range(n):
            for q in range(indptr[i], indptr[i + 1]):
                j = j_p[q]
                s = sid_p[q]
                r2 = 0.0
                for k in range(d):
                    x = pos[j, k] + shift_sc[s, k] - pos[i, k]
                    dv[k] = x
                    r2 += x * x
                # class without branches: 0 FAR, 1 MID, 2 rest, 3 beyond the cutoff (dropped)
                cls = (np.int64(r2 < far2) * (1 + np.int64(r2 < mid_lo2 or r2 >= mid_hi2))
                       + 3 * np.int64(r2 >= rc2))
                cls = min(cls, 3)
                m = nb[cls]
                bi[cls, m] = i
                bj[cls, m] = j
                bq[cls, m] = q
                br2[cls, m] = r2
                for k in range(d):
                    bd[cls, m, k] = dv[k]
                nb[cls] = m + 1
                if m + 1 < CHUNK:
                    continue
                nb[3] = 0
                if cls < 3:
                    energy += flush(d, cls, nb, bi, bj, bq, bd, br2, bu, bg, bh, p, c, korder,
                                    order, want_virial, want_hessian, forces, virial, slot_ij,
                                    slot_ji, slot_d, hdata, over, over_r2)
        for cls in range(3):
            energy += flush(d, cls, nb, bi, bj, bq, bd, br2, bu, bg, bh, p, c, korder, order,
                            want_virial, want_hessian, forces, virial, slot_ij, slot_ji, slot_d,
                            hdata, over, over_r2)
        n_overlap = over[0]
        worst = over[1]
        if n_overlap:
            energy = np.inf
        return energy, forces, virial, worst, n_overlap

    return everaers_sum


#: The pair sum compiled per dimension (d = 2, 3), so that loops over d unroll.
everaers_sum = {d: _make_everaers_sum(d) for d in (2, 3)}

EMPTY_SLOTS = np.zeros(0, dtype=np.int64)
EMPTY_HDATA = np.zeros((0, 3, 3))
