"""Bulk loops over a pair list (numba): energy, forces, virial and Hessian blocks.

One loop serves every combination of requested properties; the pair math is the single-pair
kernel of :mod:`ase_vdwcomposite.potentials.everaers` truncated by
:mod:`ase_vdwcomposite.potentials.cutoff`, so bulk, Hessian and single-pair values agree exactly.
"""
import numpy as np
from numba import njit

from ..potentials.cutoff import C_RC, apply_cutoff
from ..potentials.everaers import FASTMATH, everaers_pair


def _make_everaers_sum(d):
    @njit(cache=True, fastmath=FASTMATH)
    def everaers_sum(pos, indptr, j_p, sid_p, shift_sc, p, c, order, want_virial,
                     want_hessian, slot_ij, slot_ji, slot_d, hdata):
        """Sum the truncated Everaers potential over the pairs.

        ``pos`` (N, d) Å, wrapped as the neighbour list's ``wrap_nc`` says; pair q (CSR:
        ``indptr[i]:indptr[i+1]`` for atom i) joins i and the image j_p[q] +
        shift_sc[sid_p[q]] (Å).  ``order`` 0:
        energy only, 1: + forces.  With ``want_hessian`` the (d × d) pair blocks are added into
        ``hdata`` (nblocks, 3, 3) at the slots of the Hessian pattern.

        Returns (energy eV, forces (N, d) eV/Å, virial (d, d) eV = Σ U'(r) D⊗D / r,
        overlap pair index (−1 if none: otherwise the pair of smallest centre distance ≤ 2R),
        number of overlapping pairs).
        """
        n = pos.shape[0]
        rc2 = c[C_RC] * c[C_RC]
        korder = 2 if want_hessian else (1 if (order >= 1 or want_virial) else 0)
        energy = 0.0
        forces = np.zeros((n, d))
        virial = np.zeros((d, d))
        worst = -1
        worst_r2 = np.inf
        n_overlap = 0
        dv = np.empty(d)
        xi = np.empty(d)
        fi = np.empty(d)
        for i in range(n):
            for k in range(d):
                xi[k] = pos[i, k]
                fi[k] = 0.0
            for q in range(indptr[i], indptr[i + 1]):
                j = j_p[q]
                s = sid_p[q]
                r2 = 0.0
                for k in range(d):
                    x = pos[j, k] + shift_sc[s, k] - xi[k]
                    dv[k] = x
                    r2 += x * x
                if r2 >= rc2:
                    continue
                u, g, d2u = everaers_pair(r2, -1.0, p, korder)  # g = U'(r)/r
                if u == np.inf:  # r <= 2R
                    n_overlap += 1
                    if r2 < worst_r2:
                        worst_r2 = r2
                        worst = q
                    energy = np.inf
                    continue
                u, g, d2u = apply_cutoff(r2, -1.0, u, g, d2u, c)
                energy += u
                if korder == 0:
                    continue
                if order >= 1:
                    for k in range(d):
                        f = g * dv[k]
                        fi[k] += f
                        forces[j, k] -= f
                if want_virial:
                    for k in range(d):
                        for m in range(d):
                            virial[k, m] += g * dv[k] * dv[m]
                if want_hessian:
                    # K = U'' n⊗n + (U'/r)(I − n⊗n); H_ii += K, H_jj += K, H_ij −= K, H_ji −= K
                    a = (d2u - g) / r2
                    si, sj, sd_i, sd_j = slot_ij[q], slot_ji[q], slot_d[i], slot_d[j]
                    for k in range(d):
                        for m in range(d):
                            kk = a * dv[k] * dv[m]
                            if k == m:
                                kk += g
                            hdata[si, k, m] -= kk
                            hdata[sj, k, m] -= kk
                            hdata[sd_i, k, m] += kk
                            hdata[sd_j, k, m] += kk
            for k in range(d):
                forces[i, k] += fi[k]
        return energy, forces, virial, worst, n_overlap
    return everaers_sum


#: The pair sum compiled per dimension (d = 2, 3), so that loops over d unroll.
everaers_sum = {d: _make_everaers_sum(d) for d in (2, 3)}


EMPTY_SLOTS = np.zeros(0, dtype=np.int64)
EMPTY_HDATA = np.zeros((0, 3, 3))
