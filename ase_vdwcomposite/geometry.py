"""Geometry every layer shares: the scene (2D or 3D, read from an ``ase.Atoms``), the particle
radius from ``info``, and the one contact tolerance.

A scene is **2D** when pbc[2] is False, every z is exactly 0 and the first two cell vectors lie
in the xy plane; it is then computed on (N, 2) arrays with the 2 × 2 in-plane cell — no work on z.
Anything else is 3D.  For stress a 2D scene uses V = (in-plane area) × |a₃|, with a₃ the third
cell vector (which must then be non-zero); its z components of stress are 0.
"""
from dataclasses import dataclass

import numpy as np

from ._jit import jit
from .errors import AggregateError, GeometryError, plain

#: Relative tolerance on the contact distance 2R that joins particles of one aggregate (the
#: builders place them at 2R to rounding; beyond it a contact is broken, docs/model.md §5).
CONTACT_TOLERANCE = 1e-4


@jit
def _scan_positions(pos, xy):
    """(first atom with a non-finite position or −1, how many, whether any z ≠ 0) of (N, 3)
    positions, in one pass that also copies x and y into ``xy`` (N, 2) — the 2D scene's
    positions (numpy's strided copy of ``pos[:, :2]`` costs as much as the scan)."""
    first, nbad, z_any = -1, 0, False
    for i in range(pos.shape[0]):
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        xy[i, 0] = x
        xy[i, 1] = y
        if not (x - x == 0.0 and y - y == 0.0 and z - z == 0.0):  # inf or NaN
            nbad += 1
            if first < 0:
                first = i
        elif z != 0.0:
            z_any = True
    return first, nbad, z_any


@jit
def _embed2(v, out):
    """out (N, 3) ← v (N, 2) with z = 0."""
    for i in range(v.shape[0]):
        out[i, 0] = v[i, 0]
        out[i, 1] = v[i, 1]
        out[i, 2] = 0.0


def equal_arrays(a, b):
    """Exact equality of two optional arrays (None, or shape, dtype and bytes); compiled for
    large contiguous arrays (two copies of a large array cost more than the comparison)."""
    if a is None or b is None:
        return a is None and b is None
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.nbytes > 4096 and a.flags.c_contiguous and b.flags.c_contiguous:
        word = np.uint64 if a.nbytes % 8 == 0 else np.uint8
        return _words_equal(a.reshape(-1).view(word), b.reshape(-1).view(word))
    return a.tobytes() == b.tobytes()


@jit
def _words_equal(a, b):
    """a == b elementwise over unsigned words (bit patterns: NaN equals the same NaN)."""
    for i in range(a.shape[0]):
        if a[i] != b[i]:
            return False
    return True


@dataclass(frozen=True)
class Scene:
    dim: int                 #: 2 or 3
    positions: np.ndarray    #: (N, dim) Å
    cell: np.ndarray         #: (dim, dim) Å, rows are lattice vectors
    pbc: np.ndarray          #: (dim,) bool
    tags: np.ndarray         #: (N,) int64 aggregate ids
    volume: float            #: Å³ for stress (nan when the cell has no volume)

    @classmethod
    def from_atoms(cls, atoms):
        pos = atoms.positions
        xy = np.empty((len(pos), 2))
        first, nbad, z_any = _scan_positions(pos, xy)
        if nbad:
            raise GeometryError(f"atom {first} has a non-finite position {pos[first].tolist()}"
                                + (f" ({nbad} atoms in all)" if nbad > 1 else ""))
        cell = np.array(atoms.get_cell())
        if not np.isfinite(cell).all():
            raise GeometryError(f"the cell has non-finite entries: {cell.tolist()}")
        pbc = np.array(atoms.get_pbc(), dtype=bool)
        tags = np.asarray(atoms.get_tags(), dtype=np.int64)
        two_d = (not pbc[2] and not z_any and not cell[:2, 2].any())
        if two_d:
            area = abs(np.linalg.det(cell[:2, :2]))
            volume = area * np.linalg.norm(cell[2])
            return cls(2, xy, cell[:2, :2].copy(), pbc[:2].copy(),
                       tags, volume if volume > 0 else np.nan)
        volume = abs(np.linalg.det(cell))
        return cls(3, np.array(pos, dtype=float), cell, pbc, tags, volume if volume > 0 else np.nan)

    @property
    def natoms(self):
        return self.positions.shape[0]

    def checked_volume(self):
        """Volume for stress, Å³; raises naming the missing cell vector when there is none."""
        if not np.isfinite(self.volume):
            if self.dim == 2:
                raise GeometryError("stress of a 2D scene needs a non-zero third cell vector "
                                    "(V = area × |a3|); set e.g. atoms.cell[2] = [0, 0, Lz]")
            raise GeometryError("stress needs a cell with non-zero volume")
        return self.volume

    def embed(self, vectors_nd):
        """(N, dim) → (N, 3) with zeros in z for a 2D scene."""
        if self.dim == 3:
            return vectors_nd
        out = np.empty((vectors_nd.shape[0], 3))
        _embed2(vectors_nd, out)
        return out



def particle_radius(atoms, radius=None):
    """The particle radius R of ``atoms``, Å: ``radius`` if given, else ``atoms.info['radius']``
    (what the builders write), else the radius the attached calculator's energy uses (its
    ``radius_for(atoms)``, as :class:`~ase_vdwcomposite.CompositeCalculator` has).

    Raises ValueError when none is known, when it is not a positive length, or when two of
    them disagree (naming both): the structure and the energy cannot use two radii."""
    info = atoms.info.get("radius")
    calc = atoms.calc
    energy = calc.radius_for(atoms) if callable(getattr(calc, "radius_for", None)) else None
    if radius is None:
        radius = info if info is not None else energy
    if radius is None:
        raise ValueError("the particle radius is unknown: atoms.info has no 'radius' and the "
                         "calculator gives none; pass radius= (Å) or set atoms.info['radius']")
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive length in Å, got {plain(radius)}")
    if info is not None and float(info) != radius:
        raise ValueError(f"the particle radius {plain(radius)} Å disagrees with "
                         f"atoms.info['radius'] = {plain(float(info))} Å")
    if energy is not None and float(energy) != radius:
        raise ValueError(f"the particle radius {plain(radius)} Å disagrees with the "
                         f"{type(calc).__name__}'s {plain(float(energy))} Å (the radius its "
                         "energy uses): give both the same radius")
    return radius


def aggregate_overlap(scene, contact, tolerance=CONTACT_TOLERANCE):
    """The :class:`~ase_vdwcomposite.AggregateError` for the closest pair of particles of one
    aggregate that overlap (centre distance below ``contact · (1 − tolerance)``, ``contact`` =
    2R, Å), naming the tag, both atoms and the surface gap; None when no two do.  The
    aggregates are unwrapped with overlapping particles joined like touching ones."""
    from scipy.spatial import cKDTree

    from .neighbours import aggregate_images

    lo, hi = contact * (1.0 - tolerance), contact * (1.0 + tolerance)
    eps = 1e-9  # joins pairs from eps · contact (coincident particles aside) up to hi
    try:
        images = aggregate_images(scene.positions, scene.cell, scene.pbc, scene.tags,
                                  hi / (2.0 - eps), 1.0 - eps)
    except AggregateError:
        return None
    u = scene.positions + images @ scene.cell
    pairs = cKDTree(u).query_pairs(lo, output_type="ndarray")
    pairs = pairs[scene.tags[pairs[:, 0]] == scene.tags[pairs[:, 1]]]
    if not len(pairs):
        return None
    r = np.linalg.norm(u[pairs[:, 0]] - u[pairs[:, 1]], axis=1)
    k = int(np.argmin(r))
    i, j = sorted(int(x) for x in pairs[k])
    return AggregateError(
        f"aggregate with tag {int(scene.tags[i])}: its atoms {i} and {j} overlap: surface gap "
        f"{float(r[k]) - contact:.6g} Å (centre distance {float(r[k]):.6g} Å < 2R = "
        f"{contact:.6g} Å)" + (f"; {len(pairs)} overlapping pairs inside aggregates"
                               if len(pairs) > 1 else ""))
