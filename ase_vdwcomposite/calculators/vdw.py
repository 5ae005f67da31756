"""The van der Waals term: Everaers pairs between particles of different aggregates."""
import numpy as np

from ..errors import OverlapError
from ..geometry import CONTACT_TOLERANCE
from ..neighbours import NeighbourList
from .hessian import HessianPattern
from .pairsum import EMPTY_HDATA, EMPTY_SLOTS, PAIR_VALUES, class_order, everaers_sum


class PairHessian:
    """The Hessian of a pair energy as its pairs' values: pair q of the neighbour list as it
    was (between i_p and the image of j_p, see
    :class:`~ase_vdwcomposite.neighbours.NeighbourList`) has
    K_q = U'' n⊗n + U'/r (I − n⊗n), with ``values[q, 0]`` = U'/r (eV/Å²) and
    ``values[q, 1]`` = U'' (eV/Å²) — what a reduction onto other coordinates needs, without
    the (3N, 3N) matrix (:meth:`RigidSystem.hessian` reduces it directly)."""

    def __init__(self, neighbours, values):
        # the list's arrays as they are now: a later rebuild replaces them, not these
        nl = neighbours
        self.indptr_n, self.i_p, self.j_p, self.sid_p = nl.indptr_n, nl.i_p, nl.j_p, nl.sid_p
        self.shift_sc, self.wrap_nc = nl.shift_sc, nl.wrap_nc
        self.values = values

    def matrix(self, positions):
        """The particle Hessian (scipy BSR (3N, 3N), 3×3 blocks) at ``positions`` (N, d), Å,
        those the values were computed at."""
        nl = self
        n, d = positions.shape
        w = positions - nl.wrap_nc
        x = w[nl.j_p] + nl.shift_sc[nl.sid_p] - w[nl.i_p]
        g, h = self.values[:, 0, 0], self.values[:, 0, 1]
        a = (h - g) / np.einsum("pd,pd->p", x, x)
        k = a[:, None, None] * x[:, :, None] * x[:, None, :] + g[:, None, None] * np.eye(d)
        pattern = HessianPattern(n, nl.i_p, nl.j_p)
        data = np.zeros((pattern.nblocks, 3, 3))
        for slot, sign in ((pattern.slot_ij, -1.0), (pattern.slot_ji, -1.0),
                           (pattern.slot_d[nl.i_p], 1.0), (pattern.slot_d[nl.j_p], 1.0)):
            np.add.at(data[:, :d, :d], slot, sign * k)
        return pattern.matrix(data)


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

    def __init__(self, potential, cutoff, skin, contact_tolerance=CONTACT_TOLERANCE):
        self.potential = potential
        self.cutoff = cutoff
        self._p = potential.params
        self._c = cutoff.vector(potential)
        self.neighbours = NeighbourList(cutoff.cutoff, skin, potential.contact, contact_tolerance)
        self._list = None  # the list's j_p array the two below were made for
        self._order = None
        self._pattern = None

    def pair_list(self):
        """The neighbour list of the last :meth:`compute` (inter-aggregate pairs within cutoff +
        skin): what a minimiser bounds its steps by so that no pair overlaps.  A term with this
        method and a ``potential`` (its pair potential) is a pair term to
        :class:`~ase_vdwcomposite.rigid.system.RigidSystem`."""
        return self.neighbours

    def compute(self, scene, forces=False, virial=False, hessian=False):
        """Energy (eV) and, on request, forces (N, d) eV/Å, virial (d, d) eV and Hessian (BSR;
        ``hessian="pairs"``: a :class:`PairHessian`)."""
        nl = self.neighbours
        nl.update(scene.positions, scene.cell, scene.pbc, scene.tags)
        pos = scene.positions - nl.wrap_nc
        if self._list is not nl.j_p:
            # a new list (rebuilt here or by anyone: it is public): the pairs grouped by class
            # (see pairsum) and, when asked, the Hessian pattern are made once per list
            self._list = nl.j_p
            self._order = class_order(pos, nl.i_p, nl.j_p, nl.sid_p, nl.shift_sc, self._p,
                                      self._c)  # (q, i, j, sid) per pair
            self._pattern = None
        pairs = isinstance(hessian, str) and hessian == "pairs"
        if pairs:
            hdata = np.zeros((nl.npairs, 1, 2))
            hargs = (EMPTY_SLOTS, EMPTY_SLOTS, EMPTY_HDATA)
        elif hessian:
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
            pos, *self._order, nl.shift_sc, self._p, self._c, 1 if forces else 0, virial,
            PAIR_VALUES if pairs else int(bool(hessian)), *hargs, hdata)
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
        if pairs:
            out["hessian"] = PairHessian(nl, hdata)
        elif hessian:
            hdata[self._pattern.slot_d] += hdiag
            out["hessian"] = self._pattern.matrix(hdata)
        return out
