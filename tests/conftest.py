"""Shared scenes and helpers of the tests.

Plain functions (import them: ``from conftest import random_scene``) build scenes and reference
values; fixtures (ask for them by name) hold the expensive runs that several modules read, made
once per pytest run.  A module's own builders stay in that module until a second module
needs them; then they move here.

Scenes
    ``random_scene``      random aggregates, the general builder (any test)
    ``scene``             random aggregates with something to minimise (the minimiser's tests)
    ``touching``          a minimum: aggregates in contact, pairs in the well
    ``redundant_rows``    two rows of particles with redundant contacts (a RigidSystem)
    ``two_approaching``   two pairs of single particles pulled together
    ``skewed``            the same periodic system described by a triclinic cell
Checks and references
    ``reduced_gradient_norm``  ‖g‖ from the calculator's forces, independent of the minimiser
    ``intra_distances``        distances within aggregates (unchanged iff every one is rigid)
Trajectories
    ``drifting_frames``, ``write_run``  frames of aggregates drifting rigidly, with results
Fixtures: none yet (a run that several modules read goes here, made once per pytest run)
"""
import os

import numpy as np
from ase import Atoms
from threadpoolctl import threadpool_limits

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise
from ase_vdwcomposite.build.simple import random_composite
from ase_vdwcomposite.rigid.system import RigidSystem

_LIMITS = []


def pytest_configure(config):
    """Under pytest-xdist the test processes share the cores: one BLAS thread each (BLAS
    threads that wait for a core they cannot get made numpy's dense algebra several times
    slower)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        _LIMITS.append(threadpool_limits(limits=1, user_api="blas"))


#: The test files that take longest, started first: with a file per process
#: (``--dist loadfile``) the last file to start decides when the run ends.
LONGEST = ("test_readme.py", "test_no_overlap_properties.py", "test_experiments.py",
           "test_ensemble.py", "test_rigid_filter.py")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: item.path.name not in LONGEST)  # (stable: order within kept)


#: The particle radius of these scenes, Å.
R = 500.0


# --- scenes of any test -----------------------------------------------------------------------
def random_scene(dim, sizes=(4, 4, 3, 3, 2, 1), seed=0, fraction=None, min_gap=None, *,
                 radius=R, wrap=False, cutoff=None):
    """Aggregates of ``sizes`` particles (radius ``radius`` Å) placed at random at an area (2D)
    or volume (3D) ``fraction`` (default 0.3 in 2D, 0.15 in 3D), surface gaps between
    aggregates ≥ ``min_gap`` Å; wrapped into the cell if ``wrap`` (aggregates then straddle
    the boundaries); with ``CompositeCalculator(cutoff=cutoff)`` if a ``cutoff`` (Å) is given."""
    if fraction is None:
        fraction = 0.3 if dim == 2 else 0.15
    atoms = random_composite(list(sizes), radius=radius, area_fraction=fraction, dim=dim,
                             seed=seed, min_gap=min_gap)
    if wrap:
        atoms.wrap()
    if cutoff is not None:
        atoms.calc = CompositeCalculator(cutoff=cutoff)
    return atoms


def skewed(atoms):
    """The same periodic system described by a triclinic cell: a2 → a2 + a1 (and a3 → a3 + a1
    in 3D), positions unchanged (no calculator)."""
    cell = np.array(atoms.cell)
    cell[1] += cell[0]
    if atoms.pbc[2]:
        cell[2] += cell[0]
    out = atoms.copy()
    out.set_cell(cell, scale_atoms=False)
    return out


def intra_distances(atoms):
    """Distances (Å) between the particles of each aggregate, unwrapped along contacts
    (aggregates may exceed half the cell, so minimum-image distances would be wrong):
    unchanged iff every aggregate moved rigidly."""
    from ase_vdwcomposite.neighbours import aggregate_images
    tags = atoms.get_tags()
    img = aggregate_images(atoms.positions, atoms.cell.array, atoms.pbc, tags,
                           2 * atoms.info["radius"])
    u = atoms.positions + img @ atoms.cell.array
    d = np.linalg.norm(u[:, None] - u[None], axis=2)
    return d[tags[:, None] == tags[None, :]]


# --- scenes of the minimiser's tests (test_minimise, test_newton, test_landing, test_contacts)


def reduced_gradient_norm(atoms, length=R):
    """‖g‖ (eV/Å) from the calculator's atomic forces, independently of the minimiser's
    kernels (torques divided by ``length``)."""
    con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
    con = RigidAggregates(atoms) if con is None else con
    d = con.dim
    f = atoms.get_forces(apply_constraint=False)[:, :d]
    force, torque = con.bodies.generalised_forces(f, con.arms(atoms))
    single = con.bodies.rotational_dof() == 0
    torque = np.where(single if d == 2 else single[:, None], 0.0, torque)
    return float(np.sqrt((force**2).sum() + (torque**2).sum() / length**2))


def scene(dim, seed=1, sizes=(5, 3, 1, 4, 2), gap=3.0, fraction=None, pull=0.05):
    """Random aggregates (a single particle among them), wrapped into the cell; the first
    seed from ``seed`` on whose start has ‖g‖ > ``pull`` eV/Å (something to minimise)."""
    for s in range(seed, seed + 50):
        atoms = random_scene(dim, sizes, s, fraction or (0.35 if dim == 2 else 0.2), gap,
                             wrap=True)
        RigidAggregates.attach(atoms)
        atoms.calc = CompositeCalculator(cutoff=3000.0)
        if reduced_gradient_norm(atoms) > pull:
            return atoms
    raise RuntimeError("no scene with a pull")


def touching(dim, seed=3):
    """Random aggregates minimised to gtol = 1e-3 eV/Å: aggregates in contact, pairs in the
    well (contacts to find)."""
    atoms = random_scene(dim, (5, 3, 4, 2, 3), seed, 0.4 if dim == 2 else 0.25, 3.0)
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    minimise(atoms, gtol=1e-3)
    return atoms


def redundant_rows():
    """Two rows of four particles, the upper one at gaps of 1.7–2.6 Å straight above the
    lower one: four contacts across the well with parallel normals on three relative
    coordinates — a singular J Jᵀ, with a self-stress of the contact forces U' that no motion
    relieves.  A :class:`RigidSystem`."""
    gap = np.linspace(1.7, 2.6, 4)
    x = 2 * R * np.arange(4)
    pos = np.concatenate([np.stack([x, np.zeros(4), np.zeros(4)], 1),
                          np.stack([x, 2 * R + gap, np.zeros(4)], 1)]) + 5000.0
    atoms = Atoms("C8", positions=pos, cell=[30000, 30000, 1000], pbc=(1, 1, 0),
                  tags=[0] * 4 + [1] * 4)
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    return RigidSystem(atoms)


def two_approaching(dim, gaps=(40.0, 45.0)):
    """Two pairs of single particles at surface gaps ``gaps`` (Å), each pulled together,
    8 000 Å apart (beyond the 6 000 Å cutoff: independent)."""
    pos = np.array([[0, 0, 0], [2 * R + gaps[0], 0, 0], [0, 8000, 0],
                    [2 * R + gaps[1], 8000, 0]], float) + 500.0
    atoms = Atoms("C4", positions=pos, cell=[20000, 20000, 20000 if dim == 3 else 1000],
                  pbc=(1, 1, dim == 3), tags=[0, 1, 2, 3])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=6000.0)
    return atoms


# --- references and trajectories of the analysis tests -------------------------------------
def drifting_frames(n_frames, seed, drift=15.0):
    """Frames of a small 2D composite whose aggregates drift rigidly by about ``drift`` Å per
    frame, redrawn where particles of different aggregates would overlap (an error)."""
    base = random_composite([4] * 8 + [2] * 8, area_fraction=0.3, seed=seed)
    rng = np.random.default_rng(seed)
    tags = base.get_tags()
    other = tags[:, None] != tags[None, :]
    frames = []
    for k in range(n_frames):
        while True:
            atoms = base.copy()
            atoms.positions[:, :2] += rng.normal(0, drift, (tags.max() + 1, 2))[tags] * k
            if atoms.get_all_distances(mic=True)[other].min() > 2 * atoms.info["radius"]:
                break
        frames.append(atoms)
    return frames


def write_run(path, seed, n_frames=6, with_results=True, drift=15.0):
    """An ASE trajectory at ``path`` of :func:`drifting_frames`, with ``info`` time k and strain
    0.1 min(k, 3), and energy −k, zero forces and a made-up stress on every frame but frame 2
    (no results there), or on none unless ``with_results``; returns the frames."""
    from ase.calculators.singlepoint import SinglePointCalculator
    from ase.io import Trajectory
    frames = drifting_frames(n_frames, seed, drift)
    with Trajectory(str(path), "w") as traj:
        for k, atoms in enumerate(frames):
            atoms.info["time"] = float(k)
            atoms.info["strain"] = 0.1 * min(k, 3)
            if with_results and k != 2:  # frame 2 has no calculator results
                stress = np.arange(6) * 1e-6 + k * 1e-7
                atoms.calc = SinglePointCalculator(atoms, energy=-float(k),
                                                   forces=np.zeros((len(atoms), 3)),
                                                   stress=stress)
            traj.write(atoms)
    return frames
