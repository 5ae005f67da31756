"""Deformation gradients and the rigid deformation of a cell of aggregates.

A deformation gradient F (d × d) maps positions x → F x; the cell's rows (lattice vectors)
become ``cell @ F.T``.  Presets (``stretch`` λ = 1 + engineering strain along x):

* :func:`isochoric_uniaxial` — the paper's: diag(λ, 1/λ) in 2D, diag(λ, λ^-½, λ^-½) in 3D;
* :func:`uniaxial` — lateral engineering strain −ν (λ − 1) (ν the Poisson ratio);
* :func:`biaxial` — diag(λx, λy[, λz]);
* :func:`simple_shear` — I + γ e_x ⊗ e_y (x += γ y);
* any F through :class:`Deformation` with ``mode="linear"``: F(s) = I + s A.

:func:`deform` changes the cell with the aggregates moving rigidly: centres follow the cell
(fractional coordinates kept), orientations unchanged.  Moving touching aggregates' centres
affinely closes their contact by the strain times the distance of their *centres* (for the
paper's first 2.5 % step up to 125 Å against a 1.9 Å gap), which the Everaers wall cannot
take (infinite energy).  So :func:`deform` then separates the pairs the move pushed into each
other: each such pair of aggregates is translated apart along the line of the two particles'
centres, in proportion to the other aggregate's number of particles, until every pair is at
least at min(its gap before the move, the gap of the vdW well); Gauss–Seidel sweeps in a fixed
order (deterministic).  This is a starting point only — the minimiser then finds the
equilibrium in the new cell.
"""
from dataclasses import dataclass

import numpy as np

from ..calculators.scene import Scene
from ..neighbours import NeighbourList
from ..rigid.constraint import RigidAggregates

MODES = ("isochoric", "uniaxial", "biaxial", "shear", "linear")


def _check_stretch(stretch):
    stretch = float(stretch)
    if not (np.isfinite(stretch) and stretch > 0):
        raise ValueError(f"stretch must be a positive number (1 = undeformed), got {stretch!r}")
    return stretch


def _check_dim(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim)


def isochoric_uniaxial(stretch, dim=2):
    """The paper's isochoric uniaxial stretch λ along x: diag(λ, 1/λ) (2D) or
    diag(λ, λ^-½, λ^-½) (3D); det F = 1."""
    lam = _check_stretch(stretch)
    if _check_dim(dim) == 2:
        return np.diag([lam, 1.0 / lam])
    return np.diag([lam, lam**-0.5, lam**-0.5])


def uniaxial(stretch, poisson=0.0, dim=2):
    """Uniaxial stretch λ along x with lateral engineering strain −ν (λ − 1) (ν = ``poisson``;
    ν = 0: no lateral contraction)."""
    lam = _check_stretch(stretch)
    lat = 1.0 - float(poisson) * (lam - 1.0)
    if not lat > 0:
        raise ValueError(f"Poisson ratio {poisson!r} at stretch {lam!r} gives a lateral stretch "
                         f"{lat!r} <= 0")
    return np.diag([lam] + [lat] * (_check_dim(dim) - 1))


def biaxial(stretch_x, stretch_y=None, dim=2, stretch_z=1.0):
    """diag(λx, λy) (2D) or diag(λx, λy, λz) (3D); λy defaults to λx (equibiaxial)."""
    lx = _check_stretch(stretch_x)
    ly = lx if stretch_y is None else _check_stretch(stretch_y)
    if _check_dim(dim) == 2:
        return np.diag([lx, ly])
    return np.diag([lx, ly, _check_stretch(stretch_z)])


def simple_shear(gamma, dim=2):
    """Simple shear x += γ y: F = I + γ e_x ⊗ e_y."""
    f = np.eye(_check_dim(dim))
    f[0, 1] = float(gamma)
    return f


@dataclass(frozen=True)
class Deformation:
    """A one-parameter family of deformation gradients F(s), s the protocol's strain.

    Parameters
    ----------
    mode : {"isochoric", "uniaxial", "biaxial", "shear", "linear"}
        ``"isochoric"`` (default, the paper's): :func:`isochoric_uniaxial` at λ = 1 + s;
        ``"uniaxial"``: :func:`uniaxial` at λ = 1 + s with ``poisson``; ``"biaxial"``:
        λx = 1 + s, λy = 1 + ``ratio`` s (3D: λz = 1); ``"shear"``: :func:`simple_shear`, γ = s;
        ``"linear"``: F = I + s A with A = ``matrix`` (any F at s = 1).
    poisson : float
        Poisson ratio ν of ``"uniaxial"``.
    ratio : float
        ε_y / ε_x of ``"biaxial"``.
    matrix : tuple of tuples, optional
        A (d × d) of ``"linear"``.
    """

    mode: str = "isochoric"
    poisson: float = 0.0
    ratio: float = 1.0
    matrix: tuple = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"deformation mode must be one of {MODES}, got {self.mode!r}")
        if self.matrix is not None:
            m = np.asarray(self.matrix, dtype=float)
            if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] not in (2, 3):
                raise ValueError(f"matrix must be 2 × 2 or 3 × 3, got shape {m.shape}")
            object.__setattr__(self, "matrix", tuple(tuple(float(x) for x in row) for row in m))
        elif self.mode == "linear":
            raise ValueError("mode 'linear' needs matrix= (A of F = I + s A)")

    def gradient(self, strain, dim):
        """F (dim × dim) at protocol strain ``strain``."""
        s = float(strain)
        if self.mode == "isochoric":
            return isochoric_uniaxial(1.0 + s, dim)
        if self.mode == "uniaxial":
            return uniaxial(1.0 + s, self.poisson, dim)
        if self.mode == "biaxial":
            return biaxial(1.0 + s, 1.0 + self.ratio * s, dim)
        if self.mode == "shear":
            return simple_shear(s, dim)
        a = np.asarray(self.matrix)
        if a.shape[0] != _check_dim(dim):
            raise ValueError(f"matrix is {a.shape[0]} × {a.shape[0]}, the scene is {dim}D")
        return np.eye(dim) + s * a

    def todict(self):
        return dict(mode=self.mode, poisson=self.poisson, ratio=self.ratio,
                    matrix=None if self.matrix is None else [list(r) for r in self.matrix])

    @classmethod
    def fromdict(cls, d):
        m = d.get("matrix")
        return cls(d["mode"], d.get("poisson", 0.0), d.get("ratio", 1.0),
                   None if m is None else tuple(tuple(r) for r in m))


def deformed_cell(reference_cell, gradient):
    """The (3, 3) cell ``reference_cell @ F.T`` for a (d × d) F (2D: the third row is kept)."""
    cell = np.array(reference_cell, dtype=float).reshape(3, 3)
    f = np.eye(3)
    d = np.shape(gradient)[0]
    f[:d, :d] = gradient
    return cell @ f.T


@dataclass
class Separation:
    """What :func:`deform` did to keep aggregates apart: pairs pushed, sweeps, the largest
    total translation of an aggregate (Å) and the smallest gap after it (Å)."""
    pairs: int = 0
    sweeps: int = 0
    max_shift: float = 0.0
    min_gap: float = np.inf


def deform(atoms, cell, floor=None, *, radius=None, max_sweeps=2000):
    """Change the cell of ``atoms`` with rigid aggregates: centres follow the cell affinely,
    orientations are kept, then pairs the move pushed too close are separated (see the module
    docstring).

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.RigidAggregates` constraint (attached if missing).
    cell : array (3, 3)
        The new cell, Å.
    floor : float, optional
        Smallest surface gap a pair may end with unless it was closer before, Å (default
        σ/1.76 ≈ 1.93 Å, the gap of the Everaers well for the paper's particles).
    radius : float, optional
        Particle radius R, Å (default the constraint's).
    max_sweeps : int
        Gauss–Seidel sweeps before giving up (RuntimeError).

    Returns
    -------
    Separation
    """
    con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
    if con is None:
        con = RigidAggregates.attach(atoms)
    R = float(con.radius if radius is None else radius)
    floor = 1.9304 if floor is None else float(floor)
    contact = 2.0 * R
    before = Scene.from_atoms(atoms)
    close = NeighbourList(contact + floor, 0.0, contact, con.tolerance)
    close.update(before.positions, before.cell, before.pbc, before.tags)
    gaps0 = _pair_gaps(before, close, contact)
    con.set_cell(atoms, cell)
    scene = Scene.from_atoms(atoms)
    agg_n = con.bodies.agg_n
    size_a = np.bincount(agg_n).astype(float)
    out = Separation()
    shift_a = np.zeros((size_a.size, scene.dim))
    skin = 2.0 * contact
    pos = scene.positions.copy()
    nl = None
    moved_since = np.inf
    for sweep in range(max_sweeps):
        if nl is None or moved_since > 0.5 * skin:
            nl = NeighbourList(contact + floor, skin, contact, con.tolerance)
            nl.update(pos, scene.cell, scene.pbc, scene.tags)
            pair_target = _targets(nl, gaps0, floor)
            moved_since = 0.0
        D = pos[nl.j_p] - pos[nl.i_p] + nl.S_p @ scene.cell
        r = np.sqrt(np.einsum("pc,pc->p", D, D))
        bad = np.flatnonzero(r - contact < pair_target - 1e-9)
        if sweep == 0:
            out.min_gap = float((r - contact).min(initial=np.inf))
        if not bad.size:
            break
        out.sweeps = sweep + 1
        out.pairs += bad.size
        step_max = 0.0
        for p in bad:  # Gauss–Seidel: each push sees the ones before it
            i, j = nl.i_p[p], nl.j_p[p]
            ai, aj = agg_n[i], agg_n[j]
            if ai == aj:
                raise RuntimeError(f"atoms {i} and {j} of one aggregate meet across the "
                                   "periodic boundary: the cell is too small for it")
            d = pos[j] - pos[i] + nl.S_p[p] @ scene.cell
            rr = np.sqrt(d @ d)
            delta = pair_target[p] - (rr - contact)
            if delta <= 1e-9:
                continue
            n = d / rr
            delta = delta * (1 + 1e-6) + 1e-9
            wi = size_a[aj] / (size_a[ai] + size_a[aj])
            si, sj = -wi * delta * n, (1 - wi) * delta * n
            pos[agg_n == ai] += si
            pos[agg_n == aj] += sj
            shift_a[ai] += si
            shift_a[aj] += sj
            step_max = max(step_max, delta)
        moved_since += step_max
    else:
        raise RuntimeError(f"deform: pairs still overlap after {max_sweeps} separation sweeps")
    out.max_shift = float(np.sqrt((shift_a**2).sum(axis=1)).max(initial=0.0))
    if out.pairs:
        D = pos[nl.j_p] - pos[nl.i_p] + nl.S_p @ scene.cell
        out.min_gap = float((np.sqrt(np.einsum("pc,pc->p", D, D)) - contact).min(initial=np.inf))
        atoms.positions[:, :scene.dim] = pos
        con._last = None  # rigid translations: the constraint re-fits exactly
    return out


def _pair_gaps(scene, nl, contact):
    """{(i, j, S): surface gap, Å} of the pairs of a neighbour list (S relative to the
    positions, so a pair keeps its key when the cell changes rigidly)."""
    D = scene.positions[nl.j_p] - scene.positions[nl.i_p] + nl.S_p @ scene.cell
    gap = np.sqrt(np.einsum("pc,pc->p", D, D)) - contact
    keys = [(int(i), int(j), tuple(int(s) for s in S)) for i, j, S in zip(nl.i_p, nl.j_p, nl.S_p)]
    return dict(zip(keys, gap))


def _targets(nl, gaps0, floor):
    """Target gap of every listed pair: min(gap before the move, floor)."""
    out = np.full(nl.npairs, floor)
    if gaps0:
        for p, (i, j, S) in enumerate(zip(nl.i_p, nl.j_p, nl.S_p)):
            g = gaps0.get((int(i), int(j), tuple(int(s) for s in S)))
            if g is not None and g < floor:
                out[p] = g
    return out
