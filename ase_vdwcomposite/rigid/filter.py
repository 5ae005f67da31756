"""``RigidBodyFilter``: rigid-body coordinates for ASE's own optimisers, in the style of
``ase.filters`` (``UnitCellFilter``, ``FrechetCellFilter``)::

    from ase.optimize import FIRE
    from ase_vdwcomposite.rigid import RigidBodyFilter

    FIRE(RigidBodyFilter(atoms), trajectory="relax.traj").run(fmax=0.01)

The filter's "positions" are two rows per aggregate: its centre (Å) and its rotation vector θ
relative to the orientation the filter started from, times a length L (default the particle
radius), so that both are lengths; in 2D the rotation is the angle in the first column.  Its
"forces" are the matching generalised forces: the aggregate's total force (eV/Å) and
J_l(θ)ᵀ τ / L, the torque τ divided by L (mapped by the rotation's left Jacobian in 3D; exactly
τ / L in 2D and at the starting orientation).  So ASE's ``fmax`` — the largest row norm — is
the largest aggregate force or torque / length, eV/Å, which an ASE optimiser drives down like
atomic forces.  The trajectories those optimisers write hold every particle (the filter yields
the atoms).

This is a gradient-only criterion: it stops on plateaus and at saddles too.  For a verified
minimum use :func:`~ase_vdwcomposite.minimise` or :class:`~ase_vdwcomposite.rigid.RigidNewton`.
"""
import numpy as np
from ase.optimize.optimize import OptimizableAtoms

from ..errors import plain
from ..geometry import particle_radius
from .bodies import left_jacobian, rotation_angles, rotation_matrices
from .constraint import RigidAggregates


class RigidBodyFilter:
    """Rigid-body coordinates of the aggregates of ``atoms`` (see the module docstring).

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator giving forces; the aggregates come from the attached
        :class:`RigidAggregates` (one is attached from the tags and the particle radius —
        ``info['radius']``, else the calculator's,
        :func:`~ase_vdwcomposite.geometry.particle_radius` — when there is none).  A radius of
        the constraint, ``info`` or the calculator that disagrees with another is refused
        (ValueError).
    length : float, optional
        Rotation length scale L, Å (default: the particle radius): the coordinate of a rotation
        by θ is L·θ, its force torque / L.
    """

    def __init__(self, atoms, length=None):
        con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
        if con is not None:
            particle_radius(atoms, con.radius)
        self.atoms = atoms
        self.constraint = con if con is not None else RigidAggregates.attach(atoms)
        self.length = float(self.constraint.radius if length is None else length)
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be a positive length in Å, got {plain(length)}")
        self.dim = self.constraint.dim
        self.naggregates = self.constraint.bodies.naggregates
        _, self._reference = self.constraint.poses(atoms)  # θ = 0: the starting orientations
        self._theta = np.zeros((self.naggregates, 1 if self.dim == 2 else 3))
        self._seen = atoms.positions.copy()  # the positions _theta describes

    def __len__(self):
        """Rows of :meth:`get_positions`: two per aggregate."""
        return 2 * self.naggregates

    def _rotation_vectors(self, rotations):
        """θ (A, 1 | 3) of ``rotations`` relative to the reference, continuous with the last."""
        if self._seen is not None and np.array_equal(self._seen, self.atoms.positions):
            return self._theta
        rel = rotations @ np.swapaxes(self._reference, 1, 2)
        theta = rotation_angles(rel).reshape(self._theta.shape)
        if self.dim == 2:  # unwrap the angle next to the last one (no jump at ±π)
            theta = self._theta + (theta - self._theta + np.pi) % (2 * np.pi) - np.pi
        return theta

    def get_positions(self):
        """(2A, 3): per aggregate its centre (Å) and L·θ (Å), zero-padded to 3 columns."""
        centres, rotations = self.constraint.poses(self.atoms)
        self._theta = self._rotation_vectors(rotations)
        self._seen = self.atoms.positions.copy()
        x = np.zeros((self.naggregates, 2, 3))
        x[:, 0, :self.dim] = centres
        x[:, 1, :self._theta.shape[1]] = self.length * self._theta
        return x.reshape(-1, 3)

    def set_positions(self, new, **kwargs):
        """Move the aggregates to the rigid-body coordinates ``new`` (2A, 3)."""
        x = np.asarray(new, dtype=float).reshape(self.naggregates, 2, 3)
        theta = x[:, 1, :self._theta.shape[1]] / self.length
        rel = rotation_matrices(theta[:, 0] if self.dim == 2 else theta, self.dim)
        self.constraint.set_poses(self.atoms, x[:, 0, :self.dim], rel @ self._reference)
        self._theta = theta.copy()
        self._seen = self.atoms.positions.copy()

    def get_forces(self, **kwargs):
        """(2A, 3): per aggregate its total force (eV/Å) and J_l(θ)ᵀ τ / L (eV/Å)."""
        forces = self.atoms.get_forces(apply_constraint=False)[:, :self.dim]
        self.get_positions()  # θ of the current state
        arms = self.constraint.arms(self.atoms)
        bodies = self.constraint.bodies
        total, torque = bodies.generalised_forces(forces, arms)
        g = np.zeros((self.naggregates, 2, 3))
        g[:, 0, :self.dim] = total
        if self.dim == 2:
            g[:, 1, 0] = torque / self.length
        else:
            g[:, 1] = np.einsum("aji,aj->ai", left_jacobian(self._theta), torque) / self.length
        return g.reshape(-1, 3)

    def get_potential_energy(self, force_consistent=False):
        """The energy of the atoms, eV."""
        return self.atoms.get_potential_energy(force_consistent=force_consistent)

    def get_cell(self, complete=False):
        return self.atoms.get_cell(complete)

    def get_pbc(self):
        return self.atoms.get_pbc()

    def get_global_number_of_atoms(self):
        return len(self)

    def iterimages(self):
        """What trajectories store: the atoms, every particle."""
        yield self.atoms

    def __ase_optimizable__(self):
        return OptimizableAtoms(self)

    def aggregate_forces(self):
        """The largest aggregate force and the largest torque / L, eV/Å (the two parts of
        ``fmax``)."""
        g = self.get_forces().reshape(self.naggregates, 2, 3)
        norms = np.linalg.norm(g, axis=2)
        return float(norms[:, 0].max(initial=0.0)), float(norms[:, 1].max(initial=0.0))


__all__ = ["RigidBodyFilter"]
