"""Bulk loops over a pair list (numba): energy, forces, virial and Hessian blocks.

The pair math is the single-pair kernel of :mod:`ase_vdwcomposite.potentials.everaers`
truncated by :mod:`ase_vdwcomposite.potentials.cutoff`, so bulk, Hessian and single-pair values
agree (to rounding: vector and scalar code may contract different FMAs).  Pairs are processed in
chunks.  A first pass computes separations and puts the pairs into three buffers: FAR pairs
(r ≥ max(4R, r_rep): attraction only, one branch-free formula of r² — most pairs at the paper's
cutoff), MID pairs (4R ≤ r < r_rep, r ≤ 10R: attraction plus the partial-fraction repulsion,
branch-free too), both evaluated in loops that vectorise, and the OTHERS (near contact, tail
repulsion series); among those, the NEAR pairs (2R < r < 4R, r < r_rep) are evaluated together
with no branch but the logarithm's, the rest one by one with the full kernel.  A last pass per
buffer accumulates forces, virial and Hessian blocks.  The first pass walks the list grouped by
class (:func:`class_order`, once per list build), so that its branch on the class is predictable.
"""
import numpy as np

from .._jit import jit
from ..potentials.cutoff import C_RC, C_RON, C_SHIFT, apply_cutoff, switched
from ..potentials.everaers import (P_KATT, P_KREP, P_RADIUS, P_RFAR2, P_RREP2, P_RSERIES,
                                   everaers_pair, far_attraction, near_pair, pair_inverses,
                                   repulsion_direct)

CHUNK = 512
#: ``want_hessian`` value asking for the pair values U'/r, U'' (``hdata`` (npairs, 1, 2))
#: instead of the BSR blocks.
PAIR_VALUES = 2


@jit(inline="always")
def vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, rep, switch, near):
    """U − e_shift, U'/r, U'' of nv FAR pairs (``rep`` False: attraction only), MID pairs
    (``rep`` True: and the partial-fraction repulsion) or NEAR pairs (``near`` True: 2R < r <
    4R, r < r_rep), with the cutoff switch if ``switch``.  The flags are literals at every
    call, so that the loop is branch-free (NEAR: but for the logarithm) and FAR and MID loops
    vectorise.  NEAR values are the full kernel's (the switch is exactly 1, 0, 0 below
    r_on)."""
    for m in range(nv):
        if near:
            r = np.sqrt(r2[m])
            a, b, e = near_pair(r, R, katt, krep, True, 2)
        else:
            a, b, e = far_attraction(r2[m], R, katt, 2)
            if rep or switch:
                r = np.sqrt(r2[m])
            if rep:
                ih, ip, ir = pair_inverses(r, R)
                ar, br, er = repulsion_direct(R, krep, ih, ip, ir, 2)
                a += ar
                b += br
                e += er
        a -= shift
        if switch:
            a, b, e = switched(r, a, b, e, r_on, width)
        u[m] = a
        g[m] = b
        h[m] = e


@jit
def other_values(nv, ei, ej, eq, dv, r2, u, g, h, p, c, order, over, over_r2, near):
    """Values of nv buffered pairs, in place; pairs with r ≤ 2R are counted in over[0] (the
    closest, at r² = over_r2[0], in over[1]) and dropped.  Returns the number kept.

    NEAR pairs (beyond the contact by a margin, below 4R and r_rep: most of these) are
    gathered into the scratch buffers ``near`` and evaluated together (``vector_values``), the
    rest one by one with the full kernel; the pairs keep their order, so that the sums do."""
    near_m, near_r2, nu, ng, nh = near
    lo2 = 4.0 * p[P_RADIUS] * p[P_RADIUS] * (1.0 + 1e-14)  # sqrt(r²) > 2R for certain
    hi2 = min(p[P_RFAR2], p[P_RREP2])
    nn = 0
    dropped = 0
    for m in range(nv):
        x2 = r2[m]
        if x2 > lo2 and x2 < hi2:
            near_m[nn] = m
            near_r2[nn] = x2
            nn += 1
            continue
        a, b, e = everaers_pair(x2, -1.0, p, order)  # b = U'(r)/r
        if a == np.inf:  # r <= 2R
            if x2 < over_r2[0]:
                over_r2[0] = x2
                over[1] = eq[m]
            over[0] += 1
            dropped += 1
        else:
            a, b, e = apply_cutoff(x2, -1.0, a, b, e, c)
        u[m] = a
        g[m] = b
        h[m] = e
    args = (nn, near_r2, nu, ng, nh, p[P_RADIUS], p[P_KATT], p[P_KREP], c[C_SHIFT], c[C_RON],
            c[C_RC] - c[C_RON])
    if c[C_RC] > c[C_RON]:
        _near_switched(*args)
    else:
        _near(*args)
    for k in range(nn):
        m = near_m[k]
        u[m] = nu[k]
        g[m] = ng[k]
        h[m] = nh[k]
    if not dropped:
        return nv
    kept = 0
    for m in range(nv):
        if u[m] == np.inf:
            continue
        ei[kept] = ei[m]
        ej[kept] = ej[m]
        eq[kept] = eq[m]
        r2[kept] = r2[m]
        for k in range(dv.shape[1]):
            dv[kept, k] = dv[m, k]
        u[kept] = u[m]
        g[kept] = g[m]
        h[kept] = h[m]
        kept += 1
    return kept


@jit
def accumulate(ne, ei, ej, eq, dv, r2, u, g, h, forces, virial, order, want_virial,
               want_hessian, slot_ij, slot_ji, hdiag, hdata):
    """Energy of ne evaluated pairs; adds their forces, virial and Hessian blocks."""
    if dv.shape[1] == 2:  # literal dimension: the loops over it unroll
        return _accumulate(2, ne, ei, ej, eq, dv, r2, u, g, h, forces, virial, order,
                           want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata)
    return _accumulate(3, ne, ei, ej, eq, dv, r2, u, g, h, forces, virial, order,
                       want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata)


@jit(inline="always")
def _accumulate(d, ne, ei, ej, eq, dv, r2, u, g, h, forces, virial, order, want_virial,
                want_hessian, slot_ij, slot_ji, hdiag, hdata):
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
                for kk in range(d):
                    virial[k, kk] += gm * dv[m, k] * dv[m, kk]
    if want_hessian == PAIR_VALUES:
        # per pair q: U'/r and U'' into hdata[q, 0, :] (the pair Hessian's two numbers, for a
        # caller that reduces it itself, e.g. onto rigid-body coordinates)
        for m in range(ne):
            q = eq[m]
            hdata[q, 0, 0] = g[m]
            hdata[q, 0, 1] = h[m]
    elif want_hessian:
        # K = U'' n⊗n + (U'/r)(I − n⊗n); H_ij −= K, H_ji −= K into the BSR blocks, and
        # H_ii += K, H_jj += K into the compact per-atom array hdiag (N, 3, 3), which stays in
        # cache where the BSR data does not; the caller adds hdiag to the diagonal blocks
        for m in range(ne):
            i, j, q, gm = ei[m], ej[m], eq[m], g[m]
            a = (h[m] - gm) / r2[m]
            si, sj = slot_ij[q], slot_ji[q]
            for k in range(d):
                for c in range(d):
                    kk = a * dv[m, k] * dv[m, c]
                    if k == c:
                        kk += gm
                    hdata[si, k, c] -= kk
                    hdata[sj, k, c] -= kk
                    hdiag[i, k, c] += kk
                    hdiag[j, k, c] += kk
    return energy


# Six explicit specialisations of vector_values with literal flags, each compiled once (FAR and
# MID vectorised).  (A factory would be shorter, but numba cannot cache closures that capture
# functions: every process would recompile.)
@jit
def _far(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, False, False, False)


@jit
def _far_switched(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, False, True, False)


@jit
def _mid(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, True, False, False)


@jit
def _mid_switched(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, True, True, False)


@jit
def _near(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, False, False, True)


@jit
def _near_switched(nv, r2, u, g, h, R, katt, krep, shift, r_on, width):
    vector_values(nv, r2, u, g, h, R, katt, krep, shift, r_on, width, False, True, True)


@jit
def flush_vector(rep, nv, vi, vj, vq, vd, vr2, vu, vg, vh, p, c, forces, virial, order,
                 want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata):
    """Evaluate (``vector_values``) and accumulate nv buffered FAR or MID pairs."""
    args = (nv, vr2, vu, vg, vh, p[P_RADIUS], p[P_KATT], p[P_KREP], c[C_SHIFT], c[C_RON],
            c[C_RC] - c[C_RON])
    if c[C_RC] > c[C_RON]:
        if rep:
            _mid_switched(*args)
        else:
            _far_switched(*args)
    elif rep:
        _mid(*args)
    else:
        _far(*args)
    return accumulate(nv, vi, vj, vq, vd, vr2, vu, vg, vh, forces, virial, order,
                      want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata)


@jit
def flush_other(no, oi, oj, oq, od, or2, ou, og, oh, p, c, korder, over, over_r2, near, forces,
                virial, order, want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata):
    kept = other_values(no, oi, oj, oq, od, or2, ou, og, oh, p, c, korder, over, over_r2, near)
    return accumulate(kept, oi, oj, oq, od, or2, ou, og, oh, forces, virial, order,
                      want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata)


@jit(inline="always")
def buffers(d):
    """Chunk buffers: pair ends i, j, pair index q, separation (CHUNK, d), r², U, U'/r, U''."""
    return (np.empty(CHUNK, np.int32), np.empty(CHUNK, np.int32), np.zeros(CHUNK, np.int64),
            np.empty((CHUNK, d)), np.empty(CHUNK), np.empty(CHUNK), np.empty(CHUNK),
            np.empty(CHUNK))


@jit(inline="always")
def class_bounds(p, c):
    """The squared distances (Å²) that sort pairs into classes: the cutoff r_c², FAR from
    max(4R, r_rep)², MID on [(4R)², min(r_rep, 10R)²); the rest are the OTHERS."""
    return (c[C_RC] * c[C_RC], max(p[P_RFAR2], p[P_RREP2]), p[P_RFAR2],
            min(p[P_RREP2], p[P_RSERIES] * p[P_RSERIES]))


@jit
def class_order(pos, i_p, j_p, sid_p, shift_sc, p, c):
    """The pair list in the order :func:`everaers_sum` walks it: (q, i, j, sid) (P,) each, the
    pairs grouped by the class they are in at ``pos`` — FAR, MID, the OTHERS, then those
    beyond the cutoff — in list order within a class.

    Visited in list order the class changes at random from pair to pair, and the branch on it
    is mispredicted about every other pair: a third of the pair sum's time on 10⁵ particles at
    400 nm.  Taken once per neighbour-list build; pairs that change class later cost a
    misprediction each, nothing else.  i, j and sid are copies in that order (int32, read as
    streams: a gather through q would cost more than the mispredictions at long cutoffs)."""
    npair = j_p.shape[0]
    d = pos.shape[1]
    rc2, far2, mid_lo2, mid_hi2 = class_bounds(p, c)
    cls = np.empty(npair, np.int8)
    count = np.zeros(5, np.int64)
    for q in range(npair):
        i, j, s = i_p[q], j_p[q], sid_p[q]
        r2 = 0.0
        for k in range(d):
            x = pos[j, k] + shift_sc[s, k] - pos[i, k]
            r2 += x * x
        if r2 >= rc2:
            k = 3
        elif r2 >= far2:
            k = 0
        elif r2 >= mid_lo2 and r2 < mid_hi2:
            k = 1
        else:
            k = 2
        cls[q] = k
        count[k + 1] += 1
    for k in range(4):
        count[k + 1] += count[k]
    q_t = np.empty(npair, np.int64)
    i_t = np.empty(npair, np.int32)
    j_t = np.empty(npair, np.int32)
    s_t = np.empty(npair, np.int32)
    for q in range(npair):
        t = count[cls[q]]
        count[cls[q]] += 1
        q_t[t] = q
        i_t[t] = i_p[q]
        j_t[t] = j_p[q]
        s_t[t] = sid_p[q]
    return q_t, i_t, j_t, s_t


def _make_everaers_sum(d):
    @jit
    def everaers_sum(pos, q_t, i_t, j_t, s_t, shift_sc, p, c, order, want_virial,
                     want_hessian, slot_ij, slot_ji, hdiag, hdata):
        """Sum the truncated Everaers potential over the pairs.

        ``pos`` (N, d) Å, wrapped as the neighbour list's ``wrap_nc`` says; the t-th pair
        visited is pair q_t[t] of the list, between i_t[t] and the image j_t[t] +
        shift_sc[s_t[t]] (Å): the list in :func:`class_order`'s order (any order gives the
        same sums to rounding).  ``order`` 0: energy only, 1: + forces.  With ``want_hessian``
        the (d × d) off-diagonal pair blocks are added into ``hdata`` (nblocks, 3, 3; zeroed by
        the caller) at the slots of the Hessian pattern, the diagonal ones into ``hdiag``
        (N, 3, 3; zeroed), to be added to the diagonal slots by the caller; with
        ``want_hessian == PAIR_VALUES`` instead U'/r and U'' of pair q go to ``hdata[q, 0]``
        ((npairs, 1, 2), zeroed: pairs beyond the cutoff stay 0).

        Returns (energy eV, forces (N, d) eV/Å, virial (d, d) eV = Σ U'(r) D⊗D / r,
        overlap pair index (−1 if none: otherwise the pair of smallest centre distance ≤ 2R),
        number of overlapping pairs).
        """
        n = pos.shape[0]
        rc2, far2, mid_lo2, mid_hi2 = class_bounds(p, c)
        korder = 2 if want_hessian else (1 if (order >= 1 or want_virial) else 0)
        energy = 0.0
        forces = np.zeros((n, d))
        virial = np.zeros((d, d))
        over = np.array([0, -1])  # number of overlapping pairs, the closest one
        over_r2 = np.array([np.inf])
        # chunk buffers of FAR pairs (f*), MID pairs (m*) and the OTHERS (o*); separations
        # are written into fd first and copied when the pair is not FAR
        fi, fj, fq, fd, fr2, fu, fg, fh = buffers(d)
        mi, mj, mq, md, mr2, mu, mg, mh = buffers(d)
        oi, oj, oq, od, or2, ou, og, oh = buffers(d)
        near = (np.empty(CHUNK, np.int64), np.empty(CHUNK), np.empty(CHUNK), np.empty(CHUNK),
                np.empty(CHUNK))  # scratch of flush_other
        # np.int64, not the literal 0: a literal count would compile every flush twice
        nf = np.int64(0)
        nm = np.int64(0)
        no = np.int64(0)
        for t in range(q_t.shape[0]):
            i = i_t[t]
            j = j_t[t]
            s = s_t[t]
            r2 = 0.0
            for k in range(d):
                x = pos[j, k] + shift_sc[s, k] - pos[i, k]
                fd[nf, k] = x
                r2 += x * x
            if r2 >= rc2:
                continue
            if r2 >= far2:
                fi[nf] = i
                fj[nf] = j
                fr2[nf] = r2
                if want_hessian:
                    fq[nf] = q_t[t]
                nf += 1
                if nf == CHUNK:
                    energy += flush_vector(False, nf, fi, fj, fq, fd, fr2, fu, fg, fh, p,
                                           c, forces, virial, order, want_virial,
                                           want_hessian, slot_ij, slot_ji, hdiag, hdata)
                    nf = 0
            elif r2 >= mid_lo2 and r2 < mid_hi2:
                mi[nm] = i
                mj[nm] = j
                mr2[nm] = r2
                if want_hessian:
                    mq[nm] = q_t[t]
                for k in range(d):
                    md[nm, k] = fd[nf, k]
                nm += 1
                if nm == CHUNK:
                    energy += flush_vector(True, nm, mi, mj, mq, md, mr2, mu, mg, mh, p,
                                           c, forces, virial, order, want_virial,
                                           want_hessian, slot_ij, slot_ji, hdiag, hdata)
                    nm = 0
            else:
                oi[no] = i
                oj[no] = j
                oq[no] = q_t[t]
                or2[no] = r2
                for k in range(d):
                    od[no, k] = fd[nf, k]
                no += 1
                if no == CHUNK:
                    energy += flush_other(no, oi, oj, oq, od, or2, ou, og, oh, p, c,
                                          korder, over, over_r2, near, forces, virial, order,
                                          want_virial, want_hessian, slot_ij, slot_ji,
                                          hdiag, hdata)
                    no = 0
        energy += flush_vector(False, nf, fi, fj, fq, fd, fr2, fu, fg, fh, p, c, forces,
                               virial, order, want_virial, want_hessian, slot_ij, slot_ji,
                               hdiag, hdata)
        energy += flush_vector(True, nm, mi, mj, mq, md, mr2, mu, mg, mh, p, c, forces,
                               virial, order, want_virial, want_hessian, slot_ij, slot_ji,
                               hdiag, hdata)
        energy += flush_other(no, oi, oj, oq, od, or2, ou, og, oh, p, c, korder, over,
                              over_r2, near, forces, virial, order, want_virial, want_hessian,
                              slot_ij, slot_ji, hdiag, hdata)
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
