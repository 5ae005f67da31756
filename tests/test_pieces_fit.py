"""The pieces fit: every frame a reader gives goes to every writer and reads back the same; a
converged frame reads as converged in ``ase db`` and ``ase gui``; truncated and foreign files
are named as such; ``composite`` takes the command line's mixture; overlaps inside an aggregate
are overlaps; messages show plain numbers; every command-line error exits 2."""
import itertools
import warnings

import numpy as np
import pytest
from ase.db import connect
from ase.io import Trajectory, read

from ase_vdwcomposite import AggregateError, RigidAggregates, frames
from ase_vdwcomposite.analysis.tunnelling import Threshold
from ase_vdwcomposite.build import composite, random_composite
from ase_vdwcomposite.cli import main
from ase_vdwcomposite.errors import plain
from ase_vdwcomposite.gui import CONFIG, GUI_ASE, gui_images
from ase_vdwcomposite.potentials.prony import Prony
from ase_vdwcomposite.protocols import Protocol, hold, ramp, run_strain

GTOL = 1e-3  # the runner's step tolerance, eV/Å


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("pieces") / "run.traj"
    atoms = random_composite([5, 4, 3, 3, 2, 2, 1, 1], area_fraction=0.3, seed=2, min_gap=5.0)
    run_strain(atoms, path, Protocol((ramp(0.1, 2), hold(1))), calculator=dict(cutoff=4000.0),
               progress=False, gtol=GTOL)
    return path


# --- round trips -------------------------------------------------------------------------------
READERS = {  # name → (read frame k of a file, gives the state)
    "read_frames": (lambda p, k: frames.read_frames(p)[k], False),
    "read_frames(state=True)": (lambda p, k: frames.read_frames(p, state=True)[k], True),
    "read_frame": (lambda p, k: frames.read_frame(p, k), False),
    "read_traj_frame": (lambda p, k: _traj_frame(p, k), True),
    "ase.io.read": (lambda p, k: read(p, index=k), False),
}


def _traj_frame(path, k):
    with Trajectory(str(path)) as traj:
        return frames.read_traj_frame(traj, k)


def write_traj(path, atoms):
    with Trajectory(str(path), "w") as traj:
        frames.write(traj, atoms)


def write_db(path, atoms):
    with connect(str(path), append=False) as db:
        frames.to_db(db, atoms)


WRITERS = {".traj": write_traj, ".db": write_db, ".extxyz": frames.write_extxyz}


def same_value(a, b, key):
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), key
        for k in a:
            same_value(a[k], b[k], f"{key}.{k}")
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b)), key


def same_frame(a, b, *, info=True, state=True, particle_forces=True, atol=0.0):
    """b is a read-back a: positions, cell, tags, energy and forces (to ``atol``: extxyz
    prints 8 decimals), and ``info`` (without the state unless ``state``, without the particle
    forces unless ``particle_forces``)."""
    assert np.allclose(a.positions, b.positions, rtol=0, atol=atol)
    assert np.allclose(a.cell, b.cell, rtol=0, atol=atol)
    assert np.array_equal(a.get_tags(), b.get_tags())
    assert b.get_potential_energy() == pytest.approx(a.get_potential_energy(), rel=1e-15)
    assert np.allclose(a.calc.results["forces"], b.calc.results["forces"], rtol=0, atol=atol)
    if info:
        keys = {k for k in a.info if (state or k not in frames.STATE_KEYS)
                and (particle_forces or k != frames.PARTICLE_FORCES)}
        assert keys <= set(b.info), keys - set(b.info)
        for key in keys:
            same_value(a.info[key], b.info[key], key)


@pytest.mark.parametrize("writer", WRITERS)
@pytest.mark.parametrize("reader", READERS)
def test_every_frame_read_goes_to_every_writer_and_reads_back(run, tmp_path, reader, writer):
    read_one, with_state = READERS[reader]
    frame = read_one(run, 2)
    assert frame.info["step"] == 2 and ("bonds" in frame.info) == with_state
    out = tmp_path / f"back{writer}"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        WRITERS[writer](out, frame)
    atol = 1e-8 if writer == ".extxyz" else 0.0
    keeps_state = writer != ".extxyz"
    back = frames.read_frames(out, state=True)
    assert len(back) == 1 and isinstance(back[0].constraints[0], RigidAggregates)
    same_frame(frame, back[0], state=keeps_state, atol=atol)
    assert ("bonds" in back[0].info) == (with_state and keeps_state)
    same_frame(frame, frames.read_frame(out, 0), state=False, atol=atol)
    # plain ASE reads every file the writers wrote (an ase db row keeps info as row data; a
    # .traj keeps the particle forces binary beside the atoms, where ASE does not look)
    same_frame(frame, read(out), info=writer != ".db", state=False,
               particle_forces=writer != ".traj", atol=atol)
    if writer == ".traj":
        same_frame(frame, _traj_frame(out, 0), state=keeps_state)


@pytest.mark.parametrize("order", list(itertools.permutations(WRITERS)))
def test_a_frame_passes_the_writers_in_any_order(run, tmp_path, order):
    first = frames.read_frame(run, 3, state=True)
    frame = first
    for k, suffix in enumerate(order):
        path = tmp_path / f"hop{k}{suffix}"
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            WRITERS[suffix](path, frame)
        frame = frames.read_frame(path, 0, state=True)
    same_frame(first, frame, state=False, atol=1e-8 if ".extxyz" in order else 0.0)


# --- forces: residual and particle ---------------------------------------------------------
def test_a_converged_frame_reads_as_converged_in_ase_db_and_ase_gui(run, tmp_path):
    plain_frames = frames.read_frames(run, rigid=False)
    assert all(f.info["converged"] for f in plain_frames)
    path = tmp_path / "run.db"
    with connect(path) as db:
        ids = [frames.to_db(db, f) for f in frames.read_frames(run)]
    for f in read(run, ":"):  # what plain ASE reads of the .traj
        assert np.linalg.norm(f.get_forces(), axis=1).max() <= GTOL
    db = connect(path)
    strained = [f for f in plain_frames if f.info["strain"] > 0]
    assert strained
    for f, row_id in zip(plain_frames, ids):
        row = db.get(id=row_id)
        assert row.fmax <= GTOL  # what `ase db` shows
        raw = f.info[frames.PARTICLE_FORCES]
        assert raw.shape == (len(f), 3)
        # the residual is the particle forces after the rigid projection
        rigid = frames.structure(f)
        assert np.allclose(frames.residual_forces(rigid, raw), f.get_forces(), rtol=0,
                           atol=1e-12 * np.abs(raw).max())
    # the particle forces are not small at a strained minimum: they are what fmax must not show
    assert max(np.linalg.norm(f.info[frames.PARTICLE_FORCES], axis=1).max()
               for f in strained) > 1.0
    import ase
    if tuple(int(x) for x in ase.__version__.split(".")[:2]) >= GUI_ASE:
        images = gui_images([run], CONFIG)  # ase gui's fmax: the forces it reads
        for k in range(len(images)):
            assert np.linalg.norm(images.get_forces(images[k]), axis=1).max() <= GTOL


def test_particle_forces_are_binary_in_a_traj_and_not_part_of_the_structure(run):
    with Trajectory(str(run)) as traj:
        assert frames.PARTICLE_FORCES not in traj.backend[2].info
        assert traj.backend[2].strain.get(frames.PARTICLE_FORCES).shape == (21, 3)
    frame = frames.read_frame(run, 2)
    assert frame.info[frames.PARTICLE_FORCES].shape == (21, 3)
    assert frames.PARTICLE_FORCES not in frames.structure(frame).info


# --- truncated and foreign files ---------------------------------------------------------------
@pytest.fixture
def broken(run, tmp_path):
    data = run.read_bytes()
    files = {}
    for n in (10, 200, len(data) // 2, len(data) - 500):
        files[f"cut{n}"] = tmp_path / f"cut{n}.traj"
        files[f"cut{n}"].write_bytes(data[:n])
    files["foreign"] = tmp_path / "foreign.traj"
    files["foreign"].write_text("this is not a trajectory at all, just words\n" * 3)
    return files


READS = {
    "read_frames": lambda p: frames.read_frames(p),
    "read_frame": lambda p: frames.read_frame(p),
    "read_frame(state=True)": lambda p: frames.read_frame(p, rigid=False, state=True),
    "check_trajectory": lambda p: frames.check_trajectory(p),
}


@pytest.mark.parametrize("how", READS)
def test_truncated_and_foreign_trajectories_are_named_as_such(broken, how):
    for name, path in broken.items():
        with pytest.raises(ValueError) as err:
            READS[how](path)
        text = str(err.value)
        assert str(path) in text, text
        assert ("not an ASE trajectory" if name == "foreign" else "truncated") in text, text
        assert "buffer is smaller" not in text.split("(")[0]


def test_resuming_a_foreign_file_says_it_is_not_a_trajectory(broken):
    with pytest.raises(ValueError, match="not an ASE trajectory"):
        frames.readable_frames(broken["foreign"])


@pytest.mark.parametrize("command", [
    ["strain", "{path}", "-o", "{out}", "--steps", "1,1,1,1", "-q"],
    ["view", "{path}"],
    ["view", "--print-config", "{path}"],
    ["analyze", "{path}", "-o", "{out}.csv"],
])
def test_the_cli_names_a_truncated_or_foreign_file(broken, tmp_path, capsys, command):
    for name in ("cut200", next(k for k in broken if k.startswith("cut") and k != "cut10"
                                and k != "cut200"), "foreign"):
        path = broken[name]
        argv = [a.format(path=path, out=tmp_path / "out.traj") for a in command]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err, err
        assert ("not an ASE trajectory" if name == "foreign" else "truncated") in err, err


# --- composite's mixture -------------------------------------------------------------------------
def test_composite_takes_the_command_lines_mixture_string():
    a = composite("3x4,2x2", fraction=0.1, seed=1)
    b = composite([(3, 4), (2, 2)], fraction=0.1, seed=1)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.get_tags(),
                                                                       b.get_tags())
    assert a.info["builder"]["mixture"] == [[3, 4], [2, 2]]
    assert len(composite("2×3", fraction=0.1, seed=1)) == 6


@pytest.mark.parametrize("bad, match", [
    ("25x", r"mixture entry '25x'.*COUNTxSIZE.*25x15,25x5"),
    ("f", r"mixture entry 'f'.*COUNTxSIZE"),
    (5, r"list of \(count, particles per aggregate\) pairs.*'25x15,25x5'; got 5"),
    ([(np.int64(2), 2.5)], r"mixture entry 0 is \(2, 2\.5\);.*'25x15,25x5'"),
])
def test_composite_refuses_a_mixture_naming_the_accepted_forms(bad, match):
    with pytest.raises(ValueError, match=match):
        composite(bad, fraction=0.1, seed=1)


# --- overlaps inside an aggregate ----------------------------------------------------------
def _atoms(positions, tags, cell=(10000.0, 10000.0, 1000.0)):
    from ase import Atoms
    a = Atoms(f"C{len(tags)}", positions=positions, cell=cell, pbc=(True, True, False),
              tags=tags)
    a.info["radius"] = 500.0
    return a


@pytest.mark.parametrize("positions, tags, pair, gap", [
    ([[0, 0, 0], [900, 0, 0]], [0, 0], (0, 1), -100),
    ([[0, 0, 0], [1000, 0, 0], [1000, 900, 0]], [0, 0, 0], (1, 2), -100),
    ([[100, 0, 0], [9300, 0, 0]], [0, 0], (0, 1), -200),  # across the periodic boundary
    ([[0, 0, 0], [950, 0, 0], [5000, 0, 0], [5990, 0, 0]], [0, 0, 1, 1], (0, 1), -50),
])
def test_overlapping_particles_of_one_aggregate_are_an_overlap(positions, tags, pair, gap):
    with pytest.raises(AggregateError) as err:
        RigidAggregates.attach(_atoms(positions, tags))
    text = str(err.value)
    assert f"atoms {pair[0]} and {pair[1]} overlap" in text, text
    assert f"surface gap {gap:g} Å" in text and "not in contact" not in text, text


def test_a_particle_that_does_not_touch_is_still_not_in_contact():
    with pytest.raises(AggregateError, match="atom 2 is not in contact"):
        RigidAggregates.attach(_atoms([[0, 0, 0], [1000, 0, 0], [3000, 0, 0]], [0, 0, 0]))


# --- plain numbers -------------------------------------------------------------------------------
def test_plain_shows_numbers_plain():
    assert plain(np.float64(0.0)) == "0.0" and plain(np.int64(3)) == "3"
    assert plain((np.int64(2), np.float64(2.5))) == "(2, 2.5)" and plain("x") == "'x'"
    assert plain([np.bool_(True)]) == "[True]" and plain(True) == "True"


@pytest.mark.parametrize("make", [
    lambda: composite("1x1", fraction=0.1, seed=1, radius=np.float64(-1.0)),
    lambda: composite("1x1", fraction=0.1, seed=1, dim=np.int64(4)),
    lambda: Threshold(np.float64(-1.0)),
    lambda: Prony(np.float64(-1.0), [], []),
    lambda: RigidAggregates(_atoms([[0, 0, 0]], [0]), radius=np.float64(-1.0)),
])
def test_messages_show_numbers_not_numpy_reprs(make):
    with pytest.raises(ValueError) as err:
        make()
    assert "np." not in str(err.value) and "float64" not in str(err.value), str(err.value)
    assert "-1.0" in str(err.value) or " 4" in str(err.value), str(err.value)


# --- exit status 2 -------------------------------------------------------------------------------
def test_view_without_a_file_is_an_error_with_exit_status_2(capsys):
    assert main(["view"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vdwcomposite view: error:") and "give a trajectory" in err


def test_view_without_a_display_exits_2(run, monkeypatch, capsys):
    # in this process (test_trajectory_gui runs the command in a fresh interpreter)
    import ase
    if tuple(int(x) for x in ase.__version__.split(".")[:2]) < GUI_ASE:
        pytest.skip("ase gui with a configuration file needs a newer ASE")
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(["view", str(run)]) == 2
    err = capsys.readouterr().err
    assert "cannot open a window" in err and "Traceback" not in err and err.count("\n") == 1
