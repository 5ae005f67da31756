"""The van der Waals term: Everaers pairs between particles of different aggregates."""
import numpy as np

from ..errors import OverlapError
from ..neighbours import NeighbourList
from .hessian import HessianPattern
from .pairsum import EMPTY_HDATA, EMPTY_SLOTS, everaers_sum


class VdWTerm:
    """Everaers energy of all inter-aggregate pairs within the cutoff.

    Parameters
    ----------
    potential : :class:`~ase_vdwcomposite.potentials.everaers.Everaers`
    cutoff : :class:`~ase_vdwcomposite.potentials.cutoff.Cutoff`
    skin : float
        Verlet skin of the neighbour list, Å.
    contact_tolerance : float
        Relative tolerance on the contact distance 2R inside an aggregate.
    """

    name = "vdw"

    def __init__(self, potential, cutoff, skin, contact_tolerance=1e-4):
        self.potential = potential
        self.cutoff = cutoff
        self._p = potential.params
        self._c = cutoff.vector(potential)
        self.neighbours = NeighbourList(cutoff.cutoff, skin, potential.contact, contact_tolerance)
        self._pattern = None

    def compute(self, scene, forces=False, virial=False, hessian=False):
        """Energy (eV) and, on request, forces (N, d) eV/Å, virial (d, d) eV and Hessian (BSR)."""
        nl = self.neighbours
        if nl.update(scene.positions, scene.cell, scene.pbc, scene.tags):
            self._pattern = None
        if hessian:
            if self._pattern is None:
                self._pattern = HessianPattern(scene.natoms, nl.i_p, nl.j_p)
            pat = self._pattern
            hdata = np.zeros((pat.nblocks, 3, 3))
            hdiag = np.zeros((scene.natoms, 3, 3))
            hargs = (pat.slot_ij, pat.slot_ji, hdiag)
        else:
            hdata = EMPTY_HDATA
            hargs = (EMPTY_SLOTS, EMPTY_SLOTS, EMPTY_HDATA)
        energy, f, w, worst, n_overlap = everaers_sum[scene.dim](
            scene.positions - nl.wrap_nc, nl.indptr_n, nl.j_p, nl.sid_p, nl.shift_sc, self._p,
            self._c, 1 if forces else 0, virial, hessian, *hargs, hdata)
        if worst >= 0:
            i, j = nl.i_p[worst], nl.j_p[worst]
            S = nl.S_p[worst]
            dist = np.linalg.norm(scene.positions[j] + S @ scene.cell - scene.positions[i])
            err = OverlapError(i, j, dist - self.potential.contact, S)
            if n_overlap > 1:
                err.args = (err.args[0] + f"; {n_overlap} overlapping pairs in all",)
            raise err
        out = {"energy": energy}
        if forces:
            out["forces"] = f
        if virial:
            out["virial"] = w
        if hessian:
            hdata[self._pattern.slot_d] += hdiag
            out["hessian"] = self._pattern.matrix(hdata)
        return out
