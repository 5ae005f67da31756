"""composite(): DLA aggregates placed by random sequential adsorption, as ase.Atoms."""
import numpy as np
import pytest
from ase.neighborlist import neighbor_list

from ase_vdwcomposite import RigidAggregates
from ase_vdwcomposite.build import PlacementError, composite
from ase_vdwcomposite.neighbours import aggregate_images

R = 500.0
SYSTEM1 = [(25, 15), (25, 5)]


def smallest_gap_between_aggregates(atoms):
    """Smallest surface gap between particles of different aggregates and between an aggregate
    and its own images, by ASE's neighbour list (independent of the builder)."""
    i, j, d, S = neighbor_list("ijdS", atoms, 2 * R + 200.0)
    tags = atoms.get_tags()
    # a pair within one aggregate belongs to one copy of it iff S = img[j] − img[i]
    img = aggregate_images(atoms.positions, atoms.cell.array, atoms.pbc, tags, 2 * R)
    own_image = (tags[i] == tags[j]) & (S != (img[j] - img[i])).any(axis=1)
    keep = (tags[i] != tags[j]) | own_image
    return (d[keep] - 2 * R).min() if keep.any() else np.inf


@pytest.mark.parametrize("fraction", [0.22, 0.26, 0.30, 0.38])
def test_paper_densities_are_placeable_with_min_gap(fraction):
    atoms = composite(SYSTEM1, radius=R, fraction=fraction, seed=3)
    assert len(atoms) == 500 and len(set(atoms.get_tags())) == 50
    assert atoms.info["fraction"] == pytest.approx(fraction, rel=1e-12)
    side = np.sqrt(500 * np.pi * R**2 / fraction)
    assert np.allclose(atoms.cell.lengths(), [side, side, 2 * R])
    assert smallest_gap_between_aggregates(atoms) >= 0.01 * R * (1 - 1e-9)
    assert isinstance(atoms.constraints[0], RigidAggregates)
    assert tuple(atoms.pbc) == (True, True, False) and not atoms.positions[:, 2].any()
    frac = atoms.get_scaled_positions(wrap=False)[:, :2]
    assert (frac >= 0).all() and (frac < 1).all()


def test_paper_cell_side_matches_design_notes():
    atoms = composite(SYSTEM1, radius=R, fraction=0.258, seed=1)
    assert atoms.cell.lengths()[0] / 10 == pytest.approx(3900, rel=2e-3)  # nm


def test_aggregates_are_intact_sized_and_numbered():
    atoms = composite(SYSTEM1, radius=R, fraction=0.3, seed=5)
    tags = atoms.get_tags()
    assert (np.diff(tags) >= 0).all()  # atoms grouped by aggregate
    _, counts = np.unique(tags, return_counts=True)
    assert sorted(counts.tolist()) == [5] * 25 + [15] * 25
    aggregate_images(atoms.positions, atoms.cell.array, atoms.pbc, tags, 2 * R, 1e-9)


def test_info_round_trips_seed_and_parameters():
    a = composite([(3, 4)], radius=R, fraction=0.1, seed=None)
    seed = a.info["seed"]
    b = composite([(3, 4)], radius=R, fraction=0.1, seed=seed)
    assert np.array_equal(a.positions, b.positions)
    c = composite([(3, 4)], radius=R, fraction=0.1, seed=seed + 1)
    assert not np.array_equal(a.positions, c.positions)
    info = a.info["builder"]
    assert info["mixture"] == [[3, 4]] and info["min_gap"] == 5.0 and info["aggregate"] == "dla"
    assert a.info["radius"] == R and a.info["dimension"] == 2 and a.info["units"] == "Å, eV"


def test_3d_and_a_given_triclinic_cell():
    atoms = composite([(10, 6), (10, 2)], radius=R, fraction=0.12, dim=3, seed=2)
    assert tuple(atoms.pbc) == (True, True, True)
    assert smallest_gap_between_aggregates(atoms) >= 5.0 * (1 - 1e-9)
    cell = np.array([[12000.0, 0, 0], [5000.0, 11000.0, 0], [0, 0, 1000.0]])
    atoms = composite([(8, 5)], radius=R, cell=cell, seed=4, min_gap=50.0)
    assert np.allclose(atoms.cell.array[:2, :2], cell[:2, :2])
    assert smallest_gap_between_aggregates(atoms) >= 50.0 * (1 - 1e-9)


def test_failure_says_how_far_it_got_and_what_to_change():
    # 8 aggregates fail to be placed, and then jam, as 40 do (at a fraction of the cost)
    with pytest.raises(PlacementError, match=r"placed \d+ of 8 aggregates.*Lower the fraction"):
        composite([(8, 15)], radius=R, fraction=0.6, seed=1, max_attempts=50)


def test_an_aggregate_never_meets_its_own_image():
    # a 12-particle aggregate in a cell barely larger than it: placed only where it clears
    for seed in range(6):
        try:
            atoms = composite([(1, 12)], radius=R, cell=[4200.0, 4200.0], seed=seed,
                              max_attempts=200)
        except PlacementError:
            continue
        assert smallest_gap_between_aggregates(atoms) >= 5.0 * (1 - 1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(mixture=[(2, 0)], fraction=0.1), "entry 0"),
    (dict(mixture=[(2.5, 3)], fraction=0.1), "two integers"),
    (dict(mixture=[], fraction=0.1), "no aggregates"),
    (dict(mixture=SYSTEM1), "exactly one of fraction"),
    (dict(mixture=SYSTEM1, fraction=0.3, cell=[1e4, 1e4]), "exactly one of fraction"),
    (dict(mixture=SYSTEM1, fraction=1.3), "fraction must be"),
    (dict(mixture=SYSTEM1, fraction=0.3, order="random"), "order must be"),
    (dict(mixture=SYSTEM1, fraction=0.3, radius=-1), "radius"),
    (dict(mixture=SYSTEM1, fraction=0.3, dim=4), "dim"),
    (dict(mixture=SYSTEM1, cell=[[1e4, 0], [0, 0]]), "degenerate"),
])
def test_bad_input_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        composite(**kwargs)


# ------------------------------------------------------------------ compression (dense packings)
def _recording_dla():
    """A DLA aggregate maker that keeps every shape it made (body frame, growth order)."""
    from ase_vdwcomposite.build import dla_aggregate
    made = []

    def aggregate(n, radius, dim, rng):
        made.append(dla_aggregate(n, radius, dim, rng))
        return made[-1]
    return aggregate, made


def _unwrapped_aggregates(atoms):
    """Each aggregate's positions in one piece (the images that join it, by contacts)."""
    tags = atoms.get_tags()
    img = aggregate_images(atoms.positions, atoms.cell.array, atoms.pbc, tags, 2 * R)
    pos = atoms.positions + img @ atoms.cell.array
    return [pos[tags == t, :atoms.info["dimension"]] for t in np.unique(tags)]


@pytest.mark.parametrize("placement", ["compress", "auto"])
def test_compression_reaches_a_3d_fraction_rsa_cannot(placement):
    # RSA jams near 7 % for 50-particle DLA aggregates in 3D
    with pytest.raises(PlacementError, match="random sequential adsorption placed"):
        composite([(20, 50)], radius=R, fraction=0.12, dim=3, seed=5, placement="rsa",
                  max_attempts=300, restarts=0)
    make, made = _recording_dla()
    atoms = composite([(20, 50)], radius=R, fraction=0.12, dim=3, seed=5, placement=placement,
                      aggregate=make, max_attempts=300, restarts=0, rigid=False)
    assert atoms.info["builder"]["placement"] == "compress"
    assert atoms.info["fraction"] == pytest.approx(0.12, rel=1e-9)
    side = (1000 * 4 / 3 * np.pi * R**3 / 0.12) ** (1 / 3)
    assert np.allclose(atoms.cell.array, side * np.eye(3), rtol=1e-9)
    assert smallest_gap_between_aggregates(atoms) >= 5.0 * (1 - 1e-9)
    # rigid: every aggregate is one of the grown shapes, moved and turned only — the same
    # distances, so the same fractal dimension
    from ase_vdwcomposite.build import fractal_dimension
    shapes = made
    for got in _unwrapped_aggregates(atoms):
        dist = np.linalg.norm(got[:, None] - got[None], axis=-1)
        match = [s for s in shapes if len(s) == len(got) and np.allclose(
            np.linalg.norm(s[:, None] - s[None], axis=-1), dist, atol=1e-6)]
        assert len(match) == 1
        assert fractal_dimension(got, R) == pytest.approx(fractal_dimension(match[0], R),
                                                          abs=1e-9)


def test_compression_in_2d_beyond_the_rsa_jam():
    atoms = composite([(12, 15), (12, 5)], radius=R, fraction=0.46, seed=2,
                      placement="compress")
    assert atoms.info["fraction"] == pytest.approx(0.46, rel=1e-9)
    assert smallest_gap_between_aggregates(atoms) >= 5.0 * (1 - 1e-9)
    assert tuple(atoms.pbc) == (True, True, False) and not atoms.positions[:, 2].any()


def test_compression_refuses_a_jammed_fraction_and_says_how_far_it_got():
    with pytest.raises(PlacementError, match=r"compression reached fraction 0\.\d+ of the "
                       r"requested 0\.6000.*jammed.*Lower the fraction"):
        composite([(4, 10)], radius=R, fraction=0.6, dim=3, seed=1, placement="compress")
    with pytest.raises(ValueError, match="placement must be one of"):
        composite([(8, 10)], radius=R, fraction=0.1, dim=3, placement="squeeze")


def test_the_compression_kernel_sees_an_aggregate_meet_its_own_image():
    # an aggregate longer than the cell is wide: the cell cannot shrink below its length
    from ase_vdwcomposite.build.compress import _Packing
    rod = np.column_stack([np.arange(6) * 2 * R * 1.01, np.zeros(6)])
    rod -= rod.mean(axis=0)
    pack = _Packing(rod, np.zeros(6, int), np.eye(2) * 7000.0, 2 * R + 5.0, 0.5)
    assert pack.clear()
    assert pack.set_lattice(np.eye(2) * 6000.0) and not pack.clear()


@pytest.mark.parametrize("change, match", [
    (dict(cell=np.eye(3) * 8000.0), "positions must be finite"),
    (dict(index=np.zeros(3, int)), "index must be one"),
    (dict(fraction=1.5), "fraction must lie"),
    (dict(radius=-1.0), "radius must be"),
    (dict(min_gap=np.nan), "min_gap must be"),
    (dict(shrink=0.0), "shrink must lie"),
    (dict(cell=np.zeros((2, 2))), "cell must be"),
])
def test_compress_names_its_bad_input(change, match):
    from ase_vdwcomposite.build import compress
    args = dict(positions=np.array([[0.0, 0.0], [5000.0, 0.0]]), index=np.array([0, 1]),
                cell=np.eye(2) * 10000.0, fraction=0.1, radius=R, min_gap=5.0)
    shrink = change.pop("shrink", 0.02)
    with pytest.raises(ValueError, match=match):
        compress(**(args | change), shrink=shrink)
