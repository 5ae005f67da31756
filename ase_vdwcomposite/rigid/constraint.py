"""``RigidAggregates``: an ASE constraint that keeps every aggregate (atoms of one tag) rigid.

Positions may change only by a rigid motion of each aggregate (2D scenes: in-plane translation
and rotation about z; 3D: full rigid motion); forces and momenta are projected onto rigid-body
modes.  So ASE's optimisers (FIRE, BFGS, ...) and MD drive rigid aggregates unchanged.

The constraint is deliberately **not stored in files**: ASE rebuilds only its own constraint
classes when reading, and a third-party ``todict`` makes ``ase.io.read``, ``ase gui`` and
``ase db`` fail on the file (docs/model.md §13).  ASE skips constraints without ``todict`` when
writing a trajectory; everything the constraint needs (tags, positions, ``info['radius']``) is in
every frame, and :meth:`RigidAggregates.attach` rebuilds it with one call.
"""
import numpy as np

from ..errors import AggregateError
from ..geometry import (CONTACT_TOLERANCE, Scene, aggregate_overlap, equal_arrays,
                        particle_radius)
from ..neighbours import aggregate_images
from .bodies import RigidBodies


def scene_of(atoms):
    """The :class:`~ase_vdwcomposite.geometry.Scene` of ``atoms``: the attached
    :class:`RigidAggregates`' (:meth:`RigidAggregates.scene`, shared by every reader of the
    same state), else read from the atoms."""
    con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
    return Scene.from_atoms(atoms) if con is None else con.scene(atoms)


class RigidAggregates:
    """Keep the aggregates of ``atoms`` (atoms sharing a tag) rigid in their current shape.

    Parameters
    ----------
    atoms : ase.Atoms
        Tags are aggregate ids; the current positions define each aggregate's shape.  Aggregates
        may straddle periodic boundaries (they are unwrapped along their contacts).
    radius : float, optional
        Particle radius R, Å; contacts are at centre distance 2R.  Default:
        ``atoms.info['radius']``, else the attached calculator's
        (:func:`~ase_vdwcomposite.geometry.particle_radius`); a radius that disagrees with
        either is refused (ValueError).
    tolerance : float
        Relative tolerance of a contact distance (default 1e-4).

    Whether the scene is 2D (z = 0, pbc[2] False, in-plane cell) or 3D is decided here, once.
    Raises :class:`~ase_vdwcomposite.AggregateError` naming the tag and atoms when an
    aggregate is not a connected cluster of touching particles.
    """

    def __init__(self, atoms, radius=None, tolerance=CONTACT_TOLERANCE):
        self.radius, self.tolerance = particle_radius(atoms, radius), float(tolerance)
        self._scene_key = None
        scene = self.scene(atoms)
        self.dim = scene.dim
        self.images_n = self._unwrap(scene)
        u = scene.positions + self.images_n @ scene.cell
        self.bodies, _ = RigidBodies.from_positions(u, scene.tags, atoms.get_masses())
        # the atoms as built are rigid by construction: no fit checks them until they move
        self._last = (atoms.positions.copy(), self._cell(atoms).copy(), None)
        self._shift_key = None

    @classmethod
    def attach(cls, atoms, radius=None, tolerance=CONTACT_TOLERANCE):
        """Build the constraint from ``atoms`` (e.g. a frame read from a trajectory) and attach
        it, replacing any ``RigidAggregates`` already there; returns it."""
        con = cls(atoms, radius, tolerance)
        atoms.set_constraint([c for c in atoms.constraints if not isinstance(c, cls)] + [con])
        return con

    def _unwrap(self, scene):
        try:
            return aggregate_images(scene.positions, scene.cell, scene.pbc, scene.tags,
                                    2 * self.radius, self.tolerance)
        except AggregateError as err:  # overlapping members are no contact: say they overlap
            overlap = aggregate_overlap(scene, 2 * self.radius, self.tolerance)
            if overlap is None:
                raise
            raise overlap from err

    @property
    def todict(self):
        raise AttributeError(
            "RigidAggregates is not stored in files (ASE cannot rebuild third-party "
            "constraints when reading); it is rebuilt from tags and positions with "
            "RigidAggregates.attach(atoms). To write an ase db row, use "
            "ase_vdwcomposite.frames.to_db(db, atoms), which leaves it out, or drop it first: "
            "atoms.set_constraint()")

    # --- geometry of the current state -------------------------------------------------------
    def scene(self, atoms):
        """The :class:`~ase_vdwcomposite.geometry.Scene` of ``atoms`` as they are, read from
        them once per state: while their positions, cell, pbc and tags stay exactly the same,
        every reader (the constraint itself, :class:`~ase_vdwcomposite.rigid.RigidSystem`, the
        deformation of a strain step) gets the same scene.  Its arrays are shared: read
        them, do not change them."""
        key = getattr(self, "_scene_key", None)
        tags = atoms.arrays.get("tags")
        if key is not None and equal_arrays(key[0], atoms.positions) \
                and equal_arrays(key[1], atoms.cell.array) and equal_arrays(key[2], atoms.pbc) \
                and equal_arrays(key[3], tags):
            return key[4]
        scene = Scene.from_atoms(atoms)
        self._scene_key = (atoms.positions.copy(), atoms.cell.array.copy(), atoms.pbc.copy(),
                           None if tags is None else tags.copy(), scene)
        return scene

    def _check(self, atoms):
        if len(atoms) != self.bodies.natoms:
            raise ValueError(f"RigidAggregates was built for {self.bodies.natoms} atoms, "
                             f"the atoms have {len(atoms)}")

    def _cell(self, atoms):
        d = self.dim
        return atoms.cell.array[:d, :d]

    def _shift(self, cell):
        """images_n @ cell (N, d), Å, remembered for the last images and cell (an integer
        matrix product over every particle on each call otherwise)."""
        key = getattr(self, "_shift_key", None)
        if key is not None and key[0] is self.images_n and np.array_equal(key[1], cell):
            return key[2]
        shift = self.images_n @ cell
        self._shift_key = (self.images_n, np.array(cell), shift)
        return shift

    def _unwrapped(self, atoms):
        """Unwrapped current positions (N, d) and the images used; re-derives the images when
        the positions were wrapped (or otherwise re-imaged) since the last call."""
        d = self.dim
        pos = atoms.positions[:, :d]
        cell = self._cell(atoms)
        u = pos + self._shift(cell)
        if self._still_posed(atoms):
            return u
        if self.bodies.fit_residual(u).max(initial=0.0) > 1e-6 * self.radius:
            self.images_n = self._unwrap(self.scene(atoms))
            u = pos + self._shift(cell)
            worst = self.bodies.fit_residual(u)
            if worst.max(initial=0.0) > 1e-6 * self.radius:
                a = int(np.argmax(worst))
                members = np.flatnonzero(self.bodies.agg_n == a)[:10].tolist()
                raise AggregateError(
                    f"aggregate {a} (atoms {members}...) is not rigid: its shape differs "
                    f"from the one the constraint was built with by {worst[a]:.3g} Å rms. "
                    "Positions were changed past the constraint (e.g. set_cell(scale_atoms=True) "
                    "or positions[...] = ...); use RigidAggregates.set_cell for cell changes")
        return u

    def _posed_rotations(self, atoms):
        """Rotations (A, d, d) of the pose the constraint last put the atoms in, while their
        positions and cell are still exactly those; else None (they must be fitted)."""
        return self._last[2] if self._still_posed(atoms) else None

    def _still_posed(self, atoms):
        """Whether positions and cell are exactly those the constraint last set."""
        last = self._last
        return last is not None and equal_arrays(last[0], atoms.positions) \
            and equal_arrays(last[1], self._cell(atoms))

    def arms(self, atoms):
        """Arms a_n = r_n − c_a (N, d) of the current state, Å."""
        return self.bodies.arms(self.bodies.pose(self._unwrapped(atoms))[1])

    def poses(self, atoms):
        """Pose of every aggregate in the current state: centres (A, d), Å, of the unwrapped
        aggregates, and rotations (A, d, d) from the body frame."""
        return self.bodies.pose(self._unwrapped(atoms))

    def set_poses(self, atoms, centres, rotations):
        """Move every aggregate exactly to the pose (centres (A, d) Å, rotations (A, d, d)),
        keeping the periodic images it is drawn with (no projection: the motion is rigid)."""
        self._check(atoms)
        d = self.dim
        cell = self._cell(atoms)
        self._unwrapped(atoms)  # refresh the images if the positions were re-imaged
        pos = atoms.positions.copy()
        rotations = np.array(rotations, dtype=float)
        pos[:, :d] = self.bodies.positions(np.asarray(centres, dtype=float), rotations) \
            - self._shift(cell)
        atoms.positions[:] = pos
        self._last = (atoms.positions.copy(), cell.copy(), rotations)

    # --- ASE constraint protocol -------------------------------------------------------------
    def adjust_positions(self, atoms, new):
        """Replace ``new`` by the closest rigid motion of every aggregate (least squares)."""
        self._check(atoms)
        d = self.dim
        self._unwrapped(atoms)  # refresh the images if the positions were re-imaged
        shift = self._shift(self._cell(atoms))
        centres, rotations = self.bodies.fitted_pose(new[:, :d] + shift)
        new[:, :d] = self.bodies.posed(centres, rotations) - shift
        if d == 2:
            new[:, 2] = atoms.positions[:, 2]
        self._last = (new.copy(), self._cell(atoms).copy(), rotations)

    def adjust_forces(self, atoms, forces):
        """Project forces onto rigid-body modes (same total force and torque per aggregate)."""
        self._project(atoms, forces)

    def adjust_momenta(self, atoms, momenta):
        """Project momenta onto rigid-body motions (same momentum and angular momentum)."""
        self._project(atoms, momenta)

    def _project(self, atoms, vectors):
        self._check(atoms)
        if vectors.dtype != float:
            raise TypeError(f"RigidAggregates projects float vectors, got {vectors.dtype}")
        rotations = self._posed_rotations(atoms)
        if rotations is None:  # moved past the constraint (or re-imaged): fit the pose
            rotations = self.bodies.fitted_pose(self._unwrapped(atoms))[1]
        self.bodies.project_rigid(rotations, vectors)

    def get_removed_dof(self, atoms):
        """3N minus the rigid-body degrees of freedom (2D: 2 + rotation per aggregate; 3D: 3 +
        0, 2 or 3 rotations for a single particle, a line, or a general body)."""
        kept = self.bodies.naggregates * self.dim + int(self.bodies.rotational_dof().sum())
        return 3 * len(atoms) - kept

    def index_shuffle(self, atoms, ind):
        """Keep the constraint for ``atoms[ind]`` (subsets keep their shapes)."""
        ind = np.arange(len(atoms))[ind]
        if len(np.unique(ind)) != len(ind):
            raise IndexError("RigidAggregates: repeated atom indices")
        self.bodies = self.bodies.subset(ind)
        self.images_n = self.images_n[ind]
        self._last = None
        self._scene_key = None

    def repeat(self, m, n):
        raise NotImplementedError(
            "RigidAggregates cannot follow atoms.repeat(): the copies would share tags. Remove "
            "it (atoms.set_constraint()), repeat, give each copy new tags, and attach again")

    def copy(self):
        new = RigidAggregates.__new__(RigidAggregates)
        new.__dict__.update(self.__dict__)
        new.images_n = self.images_n.copy()
        new.bodies = self.bodies  # never modified in place (index_shuffle replaces it)
        return new

    def __deepcopy__(self, memo):
        # atoms.copy() deep-copies constraints, and ASE copies the atoms on every calculation:
        # the bodies are never changed in place, so a copy shares them (N-sized arrays)
        return self.copy()

    def __repr__(self):
        return (f"RigidAggregates({self.bodies.naggregates} aggregates, {self.bodies.natoms} "
                f"atoms, {self.dim}D, radius={self.radius:g} Å)")

    # --- rigid cell changes ------------------------------------------------------------------
    def restore(self, atoms, positions, cell):
        """Put ``atoms`` back exactly at ``positions`` in ``cell`` (a pose they had, e.g. before
        a trial :meth:`set_cell`), without projection."""
        atoms.set_cell(cell, scale_atoms=False)
        atoms.positions[:] = positions
        self._last = None

    def set_cell(self, atoms, cell):
        """Change the cell with aggregate centres following it affinely and orientations kept
        (``atoms.set_cell(cell, scale_atoms=True)`` would distort aggregates).  For a 2D scene
        only the in-plane 2 × 2 block of ``cell`` deforms the positions."""
        self._check(atoms)
        d = self.dim
        old = self._cell(atoms)
        u = self._unwrapped(atoms)
        c = self.bodies.centres(u)
        cell = np.array(cell, dtype=float)
        if cell.shape == (3,):
            cell = np.diag(cell)
        new_cell = cell[:d, :d]
        c_new = c @ np.linalg.solve(old, new_cell)
        pos = atoms.positions.copy()
        pos[:, :d] = u + (c_new - c)[self.bodies.agg_n] - self.images_n @ new_cell
        atoms.set_cell(cell, scale_atoms=False)
        atoms.positions[:] = pos  # exact rigid motion: no projection needed
        self._last = (atoms.positions.copy(), new_cell.copy(), None)
