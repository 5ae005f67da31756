"""The energy of rigid aggregates as a function of their poses: what every minimiser drives.

:class:`RigidSystem` holds the bodies, the current pose of every aggregate (centre, rotation)
and the calculator's terms; it evaluates energy, reduced gradient and Hessian in the rigid-body
coordinates of ``jacobian.py`` (rotations scaled by a length L, so the gradient is in eV/Å), and
bounds steps so that no pair of particles can close its gap along the whole path of the step.
"""
import numpy as np
import scipy.sparse

from .._jit import jit
from ..calculators.scene import Scene
from .bodies import rotation_matrices
from .constraint import RigidAggregates
from .jacobian import rigid_gradient, rigid_hessian_coo, rigid_hessian_dense


@jit
def _step_bound(w_nc, indptr, j_p, sid_p, shift_sc, v_nc, c_n, contact, fraction):
    """Largest α ≤ 1 such that along the step α·q no listed pair closes more than ``fraction``
    of its current gap, and the smallest gap (Å).

    A particle moves by δu(t) = t v + e(t) for t ∈ [0, α], with v = δc + θ × a its velocity and
    |e(t)| ≤ t² c (c = (θ²/2 + θ³/6)|a|, the remainder of the rotation).  As |r| ≥ r̂₀·r, a
    pair's gap falls by at most α max(0, −r̂₀·(v_j − v_i)) + α² (c_i + c_j) along the whole
    path, so no pair can close — or pass through another — beyond that bound.
    """
    n, d = w_nc.shape
    alpha = 1.0
    gmin = np.inf
    x = np.empty(d)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = j_p[p]
            r2 = 0.0
            for c in range(d):
                x[c] = w_nc[j, c] + shift_sc[sid_p[p], c] - w_nc[i, c]
                r2 += x[c] * x[c]
            r = np.sqrt(r2)
            gap = r - contact
            if gap < gmin:
                gmin = gap
            w = 0.0
            for c in range(d):
                w += x[c] * (v_nc[j, c] - v_nc[i, c])
            b = max(0.0, -w / r)
            a = c_n[i] + c_n[j]
            budget = fraction * gap
            if budget <= 0.0:
                if b > 0.0 or a > 0.0:
                    alpha = 0.0
                continue
            if alpha * (b + alpha * a) > budget:
                alpha = 2.0 * budget / (b + np.sqrt(b * b + 4.0 * a * budget))
    return alpha, gmin


class RigidSystem:
    """Rigid aggregates of ``atoms`` and the energy of the attached calculator.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.CompositeCalculator` (or any calculator exposing
        ``terms`` with ``compute(scene, forces, virial, hessian)``).  Aggregates come from the
        attached :class:`RigidAggregates`, or from the tags when none is attached.
    length : float, optional
        Rotation length scale L, Å (default: the particle radius, 500 Å for the paper): the
        coordinate of a rotation by θ is L·θ, and its gradient component is torque / L.
    """

    def __init__(self, atoms, length=None):
        calc = atoms.calc
        if calc is None or not hasattr(calc, "terms"):
            raise TypeError("minimise needs atoms with a CompositeCalculator attached "
                            f"(got {type(calc).__name__})")
        if hasattr(calc, "_sync_parameters"):
            calc._sync_parameters()
        self.calc = calc
        self.terms = calc.terms
        con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
        if con is None:
            radius = atoms.info.get("radius", calc.parameters.get("radius"))
            con = RigidAggregates(atoms, radius=radius)
        self.constraint = con
        self.atoms = atoms
        self.radius = con.radius
        self.length = float(self.radius if length is None else length)
        if not (np.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be a positive length in Å, got {length!r}")
        scene = Scene.from_atoms(atoms)
        if scene.dim != con.dim:
            raise ValueError("the scene's dimension changed since RigidAggregates was built")
        self.dim, self.cell, self.pbc, self.tags = scene.dim, scene.cell, scene.pbc, scene.tags
        self.bodies = con.bodies
        u = con._unwrapped(atoms)
        self.images_nc = con.images_n @ self.cell
        self.centres, self.rotations, _ = self.bodies.fit(u)
        d = self.dim
        k = d + (1 if d == 2 else 3)
        turns = self.bodies.rotational_dof() > 0
        mask = np.ones((self.bodies.naggregates, k), bool)
        mask[:, d:] = turns[:, None]
        self.dof_ak = np.full(mask.shape, -1, dtype=np.int64)
        self.dof_ak[mask] = np.arange(mask.sum())
        self.ndof = int(mask.sum())
        self.nevaluations = 0
        self.nhessians = 0
        self._vdw = next((t for t in self.terms if hasattr(t, "neighbours")), None)

    # --- poses -------------------------------------------------------------------------------
    def positions(self, centres=None, rotations=None):
        """Particle positions (N, d), Å, of a pose (default: the current one), with the
        particles' periodic images as in the atoms."""
        c = self.centres if centres is None else centres
        r = self.rotations if rotations is None else rotations
        return self.bodies.positions(c, r) - self.images_nc

    def arms(self, rotations=None):
        return self.bodies.arms(self.rotations if rotations is None else rotations)

    def split(self, q):
        """Reduced vector (ndof,) → (δc (A, d) Å, rotation angles (A,) or vectors (A, 3) rad)."""
        d = self.dim
        full = np.zeros(self.dof_ak.shape)
        keep = self.dof_ak >= 0
        full[keep] = q[self.dof_ak[keep]]
        rot = full[:, d:] / self.length
        return full[:, :d], (rot[:, 0] if d == 2 else rot)

    def moved(self, q):
        """Pose (centres, rotations) after the step q from the current pose."""
        dc, rot = self.split(q)
        return self.centres + dc, rotation_matrices(rot, self.dim) @ self.rotations

    def step_between(self, c1, r1, c2, r2):
        """Reduced step (ndof,) that takes pose (c1, r1) to (c2, r2)."""
        from .bodies import rotation_angles
        d = self.dim
        full = np.zeros(self.dof_ak.shape)
        full[:, :d] = c2 - c1
        rot = rotation_angles(r2 @ np.swapaxes(r1, 1, 2)) * self.length
        full[:, d:] = rot[:, None] if d == 2 else rot
        keep = self.dof_ak >= 0
        return full[keep]

    def accept(self, centres, rotations):
        self.centres, self.rotations = centres, rotations

    # --- energy ------------------------------------------------------------------------------
    def scene(self, positions):
        return Scene(self.dim, positions, self.cell, self.pbc, self.tags, np.nan)

    def evaluate(self, centres=None, rotations=None, hessian=False):
        """Energy (eV), particle forces (N, d) and, with ``hessian``, the terms' particle
        Hessians (BSR), at a pose.  Raises :class:`~ase_vdwcomposite.OverlapError`."""
        scene = self.scene(self.positions(centres, rotations))
        energy = 0.0
        forces = np.zeros_like(scene.positions)
        hess = []
        for term in self.terms:
            out = term.compute(scene, forces=True, virial=False, hessian=hessian)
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

    def hessian(self, hess, forces, arms, dense=True):
        """Reduced Hessian, eV/Å²: dense (ndof, ndof) array or scipy CSR."""
        agg = self.bodies.agg_n
        if dense:
            out = np.zeros((self.ndof, self.ndof))
            for t, h in enumerate(hess):
                rigid_hessian_dense(h.indptr, h.indices, h.data, arms, agg, self.dof_ak,
                                    self.length, forces, t == 0, out)
            return out
        parts = [rigid_hessian_coo(h.indptr, h.indices, h.data, arms, agg, self.dof_ak,
                                   self.length, forces, t == 0) for t, h in enumerate(hess)]
        rows = np.concatenate([p[0] for p in parts])
        cols = np.concatenate([p[1] for p in parts])
        vals = np.concatenate([p[2] for p in parts])
        return scipy.sparse.coo_matrix((vals, (rows, cols)),
                                       shape=(self.ndof, self.ndof)).tocsr()

    # --- safety ------------------------------------------------------------------------------
    def step_bound(self, q, fraction=0.5):
        """(α, smallest gap): the largest α ≤ 1 for which the step α·q cannot close any pair
        by more than ``fraction`` of its gap along the path (nor move a particle farther than
        ``fraction`` of half the cutoff minus 2R, so pairs not in the neighbour list stay
        safe).  Rigorous for the exact rotation, not only its linearisation."""
        dc, rot = self.split(q)
        arms = self.arms()
        agg = self.bodies.agg_n
        if self.dim == 2:
            ang = np.abs(rot)
            v = dc[agg] + rot[agg][:, None] * np.stack([-arms[:, 1], arms[:, 0]], -1)
        else:
            ang = np.linalg.norm(rot, axis=1)
            v = dc[agg] + np.cross(rot[agg], arms)
        th = ang[agg]
        c = (0.5 * th**2 + th**3 / 6.0) * np.linalg.norm(arms, axis=1)
        nl = self._vdw.neighbours if self._vdw is not None else None
        alpha, gmin = 1.0, np.inf
        if nl is not None and getattr(nl, "i_p", None) is not None and nl.npairs:
            w = self.positions() - nl.wrap_nc
            alpha, gmin = _step_bound(w, nl.indptr_n, nl.j_p, nl.sid_p, nl.shift_sc, v, c,
                                      2 * self.radius, fraction)
        if nl is not None:
            reach = fraction * 0.5 * (nl.cutoff - 2 * self.radius)
            move = (np.linalg.norm(v, axis=1) + c).max(initial=0.0)
            if move * alpha > reach:
                alpha = reach / move
        return alpha, gmin

    def smallest_gap(self):
        """Smallest surface gap between listed pairs at the current pose, Å."""
        return self.step_bound(np.zeros(self.ndof))[1]

    def write(self, atoms=None):
        """Write the current pose into the atoms (exact rigid motion: bypasses projection)."""
        atoms = self.atoms if atoms is None else atoms
        atoms.positions[:, :self.dim] = self.positions()
        self.constraint._last = (atoms.positions.copy(), self.cell.copy())
