"""The energy of rigid aggregates as a function of their poses: what every minimiser drives.

:class:`RigidSystem` holds the bodies, the current pose of every aggregate (centre, rotation)
and the calculator's terms; it evaluates energy, reduced gradient and Hessian in the rigid-body
coordinates of ``jacobian.py`` (rotations scaled by a length L, so the gradient is in eV/Å), and
bounds steps so that no pair of particles can close its gap along the whole path of the step.
"""
import copy

import numpy as np
import scipy.sparse

from .._jit import jit
from ..errors import plain
from ..geometry import Scene, particle_radius
from .bodies import rotation_angles, rotation_matrices
from .constraint import RigidAggregates
from ..calculators.bonds import BondTerm
from ..calculators.vdw import PairHessian
from .path_bound import pair_path_bound, particle_motion
from .jacobian import (rigid_curvature_coo, rigid_curvature_dense, rigid_gradient,
                       rigid_hessian_coo, rigid_hessian_dense, rigid_hessian_pairs,
                       rigid_hessian_pairs_coo)


_NO_LANDING = np.zeros(0, dtype=np.bool_)


@jit
def _close_pairs(w_nc, indptr, j_p, sid_p, shift_sc, below):
    """Indices of listed pairs with a centre distance below ``below``, Å."""
    n, d = w_nc.shape
    out = np.empty(j_p.shape[0], dtype=np.int64)
    count = 0
    b2 = below * below
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = j_p[p]
            r2 = 0.0
            for c in range(d):
                x = w_nc[j, c] + shift_sc[sid_p[p], c] - w_nc[i, c]
                r2 += x * x
            if r2 < b2:
                out[count] = p
                count += 1
    return out[:count]


@jit
def _subset_csr(n, i_p, j_p, sid_p, sel):
    """The pairs ``sel`` (ascending indices into a CSR list sorted by i) as a CSR list:
    (indptr (n+1), j, image ids); indptr is np.searchsorted(i_p[sel], np.arange(n + 1))."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    j_s = np.empty(sel.shape[0], dtype=j_p.dtype)
    sid_s = np.empty(sel.shape[0], dtype=sid_p.dtype)
    for t in range(sel.shape[0]):
        q = sel[t]
        indptr[i_p[q] + 1] += 1
        j_s[t] = j_p[q]
        sid_s[t] = sid_p[q]
    for a in range(n):
        indptr[a + 1] += indptr[a]
    return indptr, j_s, sid_s


@jit
def _listed_vectors(pos_nd, wrap_nc, i_p, j_p, sid_p, shift_sc, sel):
    """The pairs ``sel`` of a list: (i, j, x) with x = (w[j] + shift_sc[sid]) − w[i], w = pos −
    wrap_nc (numpy's order of operations), Å."""
    ns, d = sel.shape[0], pos_nd.shape[1]
    i_s = np.empty(ns, dtype=i_p.dtype)
    j_s = np.empty(ns, dtype=j_p.dtype)
    x = np.empty((ns, d))
    for t in range(ns):
        q = sel[t]
        i, j = i_p[q], j_p[q]
        i_s[t], j_s[t] = i, j
        for m in range(d):
            x[t, m] = ((pos_nd[j, m] - wrap_nc[j, m]) + shift_sc[sid_p[q], m]) \
                - (pos_nd[i, m] - wrap_nc[i, m])
    return i_s, j_s, x


@jit
def _model_values(w_nc, indptr, j_p, sid_p, shift_sc, values, below, drop):
    """A copy of a PairHessian's ``values`` in which pairs at a centre distance of at least
    ``below`` (Å; ≤ 0: none) have U'' ≥ 0, and pairs with |U'/r|, |U''| ≤ ``drop`` (eV/Å²,
    < 0: none) have no values — one pass (:meth:`RigidSystem._model_pairs`)."""
    out = values.copy()
    n, d = w_nc.shape
    b2 = below * below
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if below > 0.0 and out[p, 0, 1] < 0.0:
                j = j_p[p]
                r2 = 0.0
                for c in range(d):
                    x = w_nc[j, c] + shift_sc[sid_p[p], c] - w_nc[i, c]
                    r2 += x * x
                if r2 >= b2:
                    out[p, 0, 1] = 0.0
            if drop >= 0.0 and abs(out[p, 0, 0]) <= drop and abs(out[p, 0, 1]) <= drop:
                out[p] = 0.0
    return out


@jit
def _mean_arms(particles, agg_n, arms_n, naggregates):
    """Mean arm (A, d) of every aggregate's particles among ``particles`` (each counted once,
    summed in particle order: what np.unique and np.bincount give), 0 where it has none."""
    n, d = arms_n.shape
    mark = np.zeros(n, dtype=np.bool_)
    for p in particles:
        mark[p] = True
    total = np.zeros((naggregates, d))
    count = np.zeros(naggregates, dtype=np.int64)
    for i in range(n):
        if mark[i]:
            a = agg_n[i]
            count[a] += 1
            for c in range(d):
                total[a, c] += arms_n[i, c]
    out = np.zeros((naggregates, d))
    for a in range(naggregates):
        if count[a] > 0:
            for c in range(d):
                out[a, c] = total[a, c] / count[a]
    return out


class CalculatorTerm:
    """Any ASE calculator as the one term of a :class:`RigidSystem`: energy and forces from
    ``get_potential_energy`` / ``get_forces``, the particle Hessian from
    ``get_property('hessian')`` ((3N, 3N), eV/Å², e.g. scipy BSR as matscipy's and ours; an
    ASE ``SumCalculator`` adds its members').  It has no pair list, so steps are bounded by
    the trust radius only and an overlap shows as a rejected step (the calculator must raise
    or return an infinite energy there)."""

    name = "calculator"

    def __init__(self, atoms, calc):
        self.calc = calc
        self.atoms = atoms.copy()
        self.atoms.set_constraint()
        self.atoms.calc = calc

    def compute(self, scene, forces=True, virial=False, hessian=False):
        a = self.atoms
        a.positions[:, :scene.dim] = scene.positions
        out = {"energy": float(a.get_potential_energy()),
               "forces": a.get_forces(apply_constraint=False)[:, :scene.dim]}
        if hessian:
            try:
                h = self.calc.get_property("hessian", a)
            except Exception as err:  # PropertyNotImplementedError and friends
                raise TypeError(f"{type(self.calc).__name__} gives no Hessian (property "
                                "'hessian'), which the Newton method and the minimum test "
                                "need: use an ASE optimiser on RigidBodyFilter(atoms) "
                                "instead") from err
            out["hessian"] = scipy.sparse.bsr_matrix(h, blocksize=(3, 3))
        return out


class RigidSystem:
    """Rigid aggregates of ``atoms`` and the energy of the attached calculator.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.CompositeCalculator` (its terms: the pair list bounds
        every step so that no particles overlap), or any ASE calculator with forces and, for
        the Newton method and the minimum test, the property ``hessian``
        (:class:`CalculatorTerm`).  Aggregates come from the attached
        :class:`RigidAggregates`, or from the tags and the particle radius
        (``info['radius']``, else the calculator's:
        :func:`~ase_vdwcomposite.geometry.particle_radius`) when none is attached; radii of the
        constraint, ``info`` and the calculator that disagree are refused (ValueError).
    length : float, optional
        Rotation length scale L, Å (default: the particle radius, 500 Å for the paper): the
        coordinate of a rotation by θ is L·θ, and its gradient component is torque / L.
    """

    def __init__(self, atoms, length=None):
        calc = atoms.calc
        if calc is None:
            raise TypeError("minimise needs atoms with a calculator attached (a "
                            "CompositeCalculator, or any ASE calculator with forces)")
        self.calc = calc
        con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
        if con is None:  # the radius from info, else the calculator's (particle_radius)
            con = RigidAggregates(atoms)
        else:  # the constraint's radius, refused when info or the calculator disagree
            particle_radius(atoms, con.radius)
        scene = con.scene(atoms)  # the scene the constraint read, while the atoms are unchanged
        if hasattr(calc, "terms_for"):  # (the cutoff from this scene: no second read of it)
            self.terms = calc.terms_for(atoms, scene)
        elif hasattr(calc, "terms"):
            self.terms = calc.terms
        else:  # any ASE calculator, through its public properties
            self.terms = [CalculatorTerm(atoms, calc)]
        self.constraint = con
        self.atoms = atoms
        self.radius = con.radius
        self.length = float(self.radius if length is None else length)
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be a positive length in Å, got {plain(length)}")
        if scene.dim != con.dim:
            raise ValueError("the scene's dimension changed since RigidAggregates was built")
        self.dim, self.cell, self.pbc, self.tags = scene.dim, scene.cell, scene.pbc, scene.tags
        self.bodies = con.bodies
        self.centres, self.rotations = con.poses(atoms)
        self.images_nc = con.images_n @ self.cell
        d = self.dim
        k = d + (1 if d == 2 else 3)
        turns = self.bodies.rotational_dof() > 0
        mask = np.ones((self.bodies.naggregates, k), bool)
        mask[:, d:] = turns[:, None]
        self.dof_ak = np.full(mask.shape, -1, dtype=np.int64)
        self.dof_ak[mask] = np.arange(mask.sum())
        self._dof_mask = mask
        self.ndof = int(mask.sum())
        #: The aggregate of every reduced coordinate (ndof,).
        self.dof_aggregate = np.nonzero(mask)[0]
        self._dof_index = self.dof_ak[mask]  # (the coordinates of mask's entries, in order)
        self.nevaluations = 0
        self.nhessians = 0
        self._positions = []
        self._arms = []
        # the pair term (public pair_list() and potential) bounds steps; none: trust radius only
        self._vdw = next((t for t in self.terms if callable(getattr(t, "pair_list", None))),
                         None)
        #: Pivot of every aggregate's rotation in a step, as an offset from its centre (A, d),
        #: Å: a step rotates each aggregate about its pivot (first order: the same motion).
        self.pivots = np.zeros((self.bodies.naggregates, self.dim))
        self._near = []  # [(pose and list, reach Å, pairs within it)]: step_bound's subsets
        #: Centre distance of touching particles, 2R, Å.
        self.contact_distance = 2.0 * self.radius
        #: Surface gap of the van der Waals well's minimum, Å (inf without a vdW term): the
        #: step bound lets an approaching pair close onto it in one step.
        self.well_gap = np.inf
        if self._vdw is not None:
            self.well_gap = float(self._vdw.potential.well_gap)
        #: Pairs with a gap below this are contacts (1.5 × ``well_gap``), Å.
        self.contact_gap = 1.5 * self.well_gap

    # --- poses -------------------------------------------------------------------------------
    def positions(self, centres=None, rotations=None):
        """Particle positions (N, d), Å, of a pose (default: the current one), with the
        particles' periodic images as in the atoms.  (The last four poses are remembered by
        identity: poses are new arrays, never changed in place.)"""
        c = self.centres if centres is None else centres
        r = self.rotations if rotations is None else rotations
        for cc, rr, pos in self._positions:
            if cc is c and rr is r:
                return pos
        # (writable, like the atoms' own positions: numba compiles a kernel once per array
        # type, and read-only is a type of its own; centre + arm is Bodies.positions, the
        # arms shared with :meth:`arms` at the same rotations)
        pos = c[self.bodies.agg_n] + self.arms(r) - self.images_nc
        self._positions = [(c, r, pos)] + self._positions[:3]
        return pos

    def arms(self, rotations=None):
        """Arms R_a b_n (N, d), Å, at ``rotations`` (default the current ones; the last four
        are remembered by identity, as :meth:`positions`)."""
        r = self.rotations if rotations is None else rotations
        for rr, arms in self._arms:
            if rr is r:
                return arms
        arms = self.bodies.arms(r)
        self._arms = [(r, arms)] + self._arms[:3]
        return arms

    def split(self, q):
        """Reduced vector (ndof,) → (δc (A, d) Å, rotation angles (A,) or vectors (A, 3) rad)."""
        d = self.dim
        full = np.zeros(self.dof_ak.shape)
        full[self._dof_mask] = q[self._dof_index]
        rot = full[:, d:] / self.length
        return full[:, :d], (rot[:, 0] if d == 2 else rot)

    def _pivot_shift(self, rot, pivots, rmat=None):
        """Centre shift (A, d) that turns a rotation about the centre into one about the
        pivot with the same first-order motion: o + θ × o − R(θ) o, o the pivot offset
        (``rmat``: R(θ), when the caller has it)."""
        o = self.pivots if pivots is True else pivots
        if o is False or o is None or not o.any():
            return 0.0
        rmat = rotation_matrices(rot, self.dim) if rmat is None else rmat
        if self.dim == 2:
            lin = rot[:, None] * np.stack([-o[:, 1], o[:, 0]], -1)
        else:
            lin = np.cross(rot, o)
        return o + lin - np.einsum("aij,aj->ai", rmat, o)

    def moved(self, q, centres=None, rotations=None, pivots=True):
        """Pose (centres, rotations) after the step q from the pose (centres, rotations)
        (default: the current one).  Each aggregate turns about its pivot (:attr:`pivots`,
        or the offsets ``pivots`` (A, d); False: about its centre), so the motion is the same
        to first order whatever the pivots, and exact rigid motion at every order."""
        c = self.centres if centres is None else centres
        r = self.rotations if rotations is None else rotations
        dc, rot = self.split(q)
        rmat = rotation_matrices(rot, self.dim)
        return c + dc + self._pivot_shift(rot, pivots, rmat), rmat @ r

    def step_between(self, c1, r1, c2, r2, pivots=True):
        """Reduced step (ndof,) that takes pose (c1, r1) to (c2, r2): the inverse of
        :meth:`moved` from (c1, r1) with the same ``pivots``."""
        d = self.dim
        full = np.zeros(self.dof_ak.shape)
        ang = rotation_angles(r2 @ np.swapaxes(r1, 1, 2))
        full[:, :d] = c2 - c1 - self._pivot_shift(ang, pivots)
        rot = ang * self.length
        full[:, d:] = rot[:, None] if d == 2 else rot
        return full[self._dof_mask]

    def set_pivots(self, particles):
        """Pivot of every aggregate at the mean of its ``particles`` (indices) at the current
        pose; the centre for aggregates with none."""
        self.pivots = _mean_arms(np.asarray(particles, dtype=np.int64), self.bodies.agg_n,
                                 self.arms(), self.bodies.naggregates)

    def zero_modes(self):
        """Orthonormal basis (ndof, m) of the exact zero modes of every pair energy: the
        rigid translations of the whole system, and its rotations about axes normal to
        non-periodic planes (none in a periodic cell)."""
        d = self.dim
        modes = []
        for c in range(d):
            v = np.zeros(self.ndof)
            v[self.dof_ak[:, c]] = 1.0
            modes.append(v)
        centre = self.centres.mean(axis=0)
        for a, b, axis in self._rotation_axes():
            rel = self.centres - centre
            full = np.zeros(self.dof_ak.shape)
            full[:, a], full[:, b] = -rel[:, b], rel[:, a]
            full[:, d + (0 if d == 2 else axis)] = self.length
            modes.append(full[self.dof_ak >= 0])
        q, _ = np.linalg.qr(np.array(modes).T)
        return q

    def _rotation_axes(self):
        """(a, b, axis) of the rotations among the zero modes: those in planes (a, b) with no
        periodic direction."""
        axes = [(0, 1, 2)] if self.dim == 2 else [(1, 2, 0), (2, 0, 1), (0, 1, 2)]
        return [(a, b, axis) for a, b, axis in axes if not (self.pbc[a] or self.pbc[b])]

    def pinned(self):
        """Mask (ndof,) of the coordinates left when the translation of aggregate 0 is
        fixed, or None when the zero modes include rotations (a cell not periodic in two
        directions).  Fixing it removes the translational zero modes of a periodic system
        without the dense κ Z Zᵀ term that lifting them adds to a sparse matrix: any step
        moved by a uniform translation has the same model value, and a direction of negative
        curvature outside the zero modes keeps its sign there."""
        if self._rotation_axes() or (self.dof_ak[0, :self.dim] < 0).any():
            return None
        keep = np.ones(self.ndof, bool)
        keep[self.dof_ak[0, :self.dim]] = False
        return keep

    def pair_vectors(self, centres=None, rotations=None, sel=None):
        """Listed pairs of the van der Waals neighbour list (of its last update) at a pose:
        ``(i_p, j_p, x_pd)`` with x = r_j − r_i the minimum-image vector, Å; ``sel`` picks
        pairs by their index in the list.  Empty without a vdW term."""
        nl = self._built_list()
        if nl is None:
            e = np.zeros(0, dtype=np.int64)
            return e, e, np.zeros((0, self.dim))
        pos = self.positions(centres, rotations)
        if sel is not None and np.asarray(sel).dtype.kind in "iu":  # (indices: one pass)
            return _listed_vectors(pos, nl.wrap_nc, nl.i_p, nl.j_p, nl.sid_p, nl.shift_sc,
                                   np.asarray(sel, dtype=np.int64))
        i_p, j_p, sid_p = nl.i_p, nl.j_p, nl.sid_p
        if sel is not None:
            i_p, j_p, sid_p = i_p[sel], j_p[sel], sid_p[sel]
        w = pos - nl.wrap_nc
        return i_p, j_p, w[j_p] + nl.shift_sc[sid_p] - w[i_p]

    def pair_count(self):
        """Number of pairs in the van der Waals neighbour list (of its last update)."""
        nl = self._built_list()
        return 0 if nl is None else int(nl.npairs)

    def _built_list(self):
        """The van der Waals term's neighbour list once built, else None."""
        nl = self._vdw.pair_list() if self._vdw is not None else None
        return None if nl is None or getattr(nl, "i_p", None) is None else nl

    def close_pairs(self, gap, centres=None, rotations=None):
        """Indices (into :meth:`pair_vectors`) of the listed pairs with a surface gap below
        ``gap`` Å at a pose."""
        nl = self._built_list()
        if nl is None:
            return np.zeros(0, dtype=np.int64)
        w = self.positions(centres, rotations) - nl.wrap_nc
        return _close_pairs(w, nl.indptr_n, nl.j_p, nl.sid_p, nl.shift_sc,
                            self.contact_distance + gap)

    def contact_derivative(self, r):
        """dU/dr of the van der Waals pair potential at centre distances ``r`` (Å), eV/Å
        (0 without a vdW term)."""
        if self._vdw is None:
            return np.zeros_like(np.asarray(r, dtype=float))
        return np.atleast_1d(self._vdw.potential.first_derivative(np.asarray(r, dtype=float)))

    def accept(self, centres, rotations):
        self.centres, self.rotations = centres, rotations

    # --- energy ------------------------------------------------------------------------------
    def scene(self, positions):
        return Scene(self.dim, positions, self.cell, self.pbc, self.tags, np.nan)

    def evaluate(self, centres=None, rotations=None, hessian=False):
        """Energy (eV), particle forces (N, d) and, with ``hessian``, the terms' particle
        Hessians (BSR arrays: a :class:`~..calculators.vdw.PairHessian` of the pair term, a
        :class:`~..calculators.hessian.BlockHessian` of the bonds, BSR matrices of any other
        term; what :meth:`hessian` reduces), at a pose.  Raises
        :class:`~ase_vdwcomposite.OverlapError`."""
        scene = self.scene(self.positions(centres, rotations))
        energy = 0.0
        forces = np.zeros_like(scene.positions)
        hess = []
        for term in self.terms:
            # a pair term hands over its pair values, the bonds their BSR arrays: reduced
            # without the particle Hessian
            want = "pairs" if hessian and term is self._vdw else \
                "blocks" if hessian and isinstance(term, BondTerm) else hessian
            out = term.compute(scene, forces=True, virial=False, hessian=want)
            energy += out["energy"]
            forces += out["forces"]
            if hessian:
                hess.append(out["hessian"])
        self.nevaluations += 1
        self.nhessians += bool(hessian)
        return energy, forces, hess

    def gradient(self, forces, arms):
        """Reduced gradient (ndof,), eV/Å."""
        return rigid_gradient(forces, arms, self.bodies.agg_n, self.dof_ak, self.length,
                              self.ndof)

    def hessian(self, hess, forces, arms, dense=True, convex_gap=None, drop=None):
        """Reduced Hessian, eV/Å²: dense (ndof, ndof) array or scipy CSR.  ``convex_gap`` (Å):
        pairs of a pair term with a wider surface gap count with their radial curvature U''
        clipped at 0 (an attraction's model without its negative curvature).  ``drop``
        (eV/Å²): pairs whose |U'/r| and |U''| are both at most this are left out (a model's
        far field)."""
        agg = self.bodies.agg_n
        levers = arms - self.pivots[agg]
        pairs = [h for h in hess if isinstance(h, PairHessian)]
        if convex_gap is not None or drop is not None:
            pairs = [self._model_pairs(h, convex_gap, drop) for h in pairs]
        hess = [h for h in hess if not isinstance(h, PairHessian)]
        if dense:
            out = np.zeros((self.ndof, self.ndof))
            for h in pairs:
                rigid_hessian_pairs(self.positions() - h.wrap_nc, h.indptr_n, h.j_p, h.sid_p,
                                    h.shift_sc, h.values, arms, agg, self.dof_ak, self.length,
                                    out)
            # the rotation curvature (from the total forces) comes with the first term
            first = True
            for h in hess:
                rigid_hessian_dense(h.indptr, h.indices, h.data, arms, agg, self.dof_ak,
                                    self.length, forces, first, out, levers)
                first = False
            if first:
                rigid_curvature_dense(forces, levers, agg, self.dof_ak, self.length, out)
            return out
        parts = [rigid_hessian_pairs_coo(self.positions() - h.wrap_nc, h.indptr_n, h.j_p,
                                         h.sid_p, h.shift_sc, h.values, arms, agg,
                                         self.dof_ak, self.length) for h in pairs]
        parts += [rigid_hessian_coo(h.indptr, h.indices, h.data, arms, agg, self.dof_ak,
                                    self.length, forces, t == 0, levers)
                  for t, h in enumerate(hess)]
        if not hess:
            parts.append(rigid_curvature_coo(forces, levers, agg, self.dof_ak, self.length))
        rows = np.concatenate([p[0] for p in parts])
        cols = np.concatenate([p[1] for p in parts])
        vals = np.concatenate([p[2] for p in parts])
        return scipy.sparse.coo_matrix((vals, (rows, cols)),
                                       shape=(self.ndof, self.ndof)).tocsr()

    def _model_pairs(self, h, gap=None, drop=None):
        """A PairHessian whose pairs beyond the surface ``gap`` (Å) have U'' ≥ 0, and whose
        pairs with |U'/r|, |U''| ≤ ``drop`` (eV/Å²) have none (0: the reductions skip them)."""
        out = copy.copy(h)
        out.values = _model_values(self.positions() - h.wrap_nc, h.indptr_n, h.j_p, h.sid_p,
                                   h.shift_sc, h.values,
                                   -1.0 if gap is None else self.contact_distance + gap,
                                   -1.0 if drop is None else float(drop))
        return out

    # --- safety ------------------------------------------------------------------------------
    def step_bound(self, q, fraction=0.5, landing=np.inf, projected=0.0, safe_fraction=0.5,
                   landed=None):
        """(α, smallest gap Å): the largest α ≤ 1 such that along the whole path of the step
        α·q (exact rotations about the pivots) no listed pair closes by more than its budget,
        and no particle moves farther than a quarter of (cutoff − 2R), so that pairs beyond the
        neighbour list stay beyond reach.

        A pair at gap h > ``landing`` may close to ``landing`` (Å; an approaching pair lands
        on the well in one step) or by ``fraction``·h if that is more; a pair at h ≤ landing
        by ``fraction``·h.  For pairs below ``projected`` (Å; contacts whose end point
        :meth:`Contacts.project` restores) the budget bounds only the linear closing, and the
        path only has to keep ``1 − safe_fraction`` of the gap.  The defaults are the plain
        rule: no pair closes by more than half its gap.  Pairs flagged in ``landed`` (a mask
        over the neighbour list's pairs, :mod:`.newton.landing`) land on the well at a
        projected end point: their linear closing may reach gap − ``landing``, and their path
        keeps ``safe_fraction``·``landing``.  No pair can overlap or pass through another
        along the path, by construction."""
        if not np.isfinite(q).all():  # no comparison with NaN limits a step: refuse it
            alpha, gmin = self.step_bound(np.zeros_like(q), fraction, landing, projected,
                                          safe_fraction, landed)
            return 0.0, gmin
        dc, rot = self.split(q)
        arms = self.arms()
        agg = self.bodies.agg_n
        # (one numba pass over the particles: the numpy form cost ~2 ms a call at 25 000)
        v, perp, tang, th, _, move = particle_motion(dc, rot.reshape(len(dc), -1), arms,
                                                      self.pivots, agg)
        nl = self._vdw.pair_list() if self._vdw is not None else None
        alpha, gmin, limit = 1.0, np.inf, -1
        if nl is not None and getattr(nl, "i_p", None) is not None and nl.npairs:
            w = self.positions() - nl.wrap_nc
            # no pair closes by more than twice the largest move; beyond the gap whose budget
            # exceeds that, pairs cannot limit the step
            close = 2.0 * move
            least = min(fraction, safe_fraction) if projected > 0 else fraction
            far = self.contact_distance + min(close / least, close + landing) * 1.01 + 1e-9
            # the pairs within reach of this pose's steps (None: all; the rest are only
            # measured, and give the smallest gap only when no pair is within reach)
            near = self._near_pairs(nl, w, far)
            sel, indptr, j_s, sid_s = (None, nl.indptr_n, nl.j_p, nl.sid_p) if near is None \
                else near
            mask = _NO_LANDING if landed is None else landed if sel is None else landed[sel]
            alpha, gmin, limit = pair_path_bound(w, indptr, j_s, sid_s, nl.shift_sc, v, perp,
                                                 tang, th, self.contact_distance, fraction,
                                                 landing, projected, safe_fraction, far, mask)
            if sel is not None and limit >= 0:
                limit = int(sel[limit])
        if nl is not None:
            reach = 0.25 * (nl.cutoff - 2 * self.radius)
            if move * alpha > reach:
                alpha = reach / move
                limit = -2
        #: What set the last bound: the listed pair's index, −2 the reach, −1 nothing.
        self.bound_limit = int(limit)
        return alpha, gmin

    def _near_pairs(self, nl, w, far):
        """The listed pairs within a centre distance of at least ``far`` (Å; kept: 1.5 × its
        gap) at the current pose, as (indices, indptr, j, image ids), kept for the pose's
        further calls; None where there are none (the smallest gap is then a farther pair's).
        The trial steps of one iteration all start at its pose."""
        key = (self.centres, self.rotations, nl.j_p, nl.wrap_nc, nl.shift_sc)
        cached, others = None, []
        for c in self._near:  # (at most one entry has the key)
            k = c[0]
            if k[0] is key[0] and k[1] is key[1] and k[2] is key[2] and k[3] is key[3] \
                    and k[4] is key[4]:
                cached = c
            else:
                others.append(c)
        if cached is None or cached[1] < far:
            reach = self.contact_distance + 1.5 * (far - self.contact_distance)
            sel = _close_pairs(w, nl.indptr_n, nl.j_p, nl.sid_p, nl.shift_sc, reach)
            cached = (key, reach, (sel,) + _subset_csr(len(w), nl.i_p, nl.j_p, nl.sid_p, sel))
            # (two poses: an iteration's start, and the end point its projection checks)
            self._near = [cached] + others[:1]
        return cached[2] if len(cached[2][0]) else None

    def smallest_gap(self):
        """Smallest surface gap between listed pairs at the current pose, Å."""
        return self.step_bound(np.zeros(self.ndof))[1]

    def write(self, atoms=None):
        """Write the current pose into the atoms (exact rigid motion: bypasses projection)."""
        atoms = self.atoms if atoms is None else atoms
        self.constraint.set_poses(atoms, self.centres, self.rotations)
