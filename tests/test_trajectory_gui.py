"""Trajectories readable by plain ASE (read, gui, db), the constraint rebuilt in one call, ase gui
at true size, pictures."""
import subprocess
import sys

import numpy as np
import pytest
from ase.io import Trajectory, read, write
from ase.optimize import FIRE

from ase_vdwcomposite import CompositeCalculator, RigidAggregates
from ase_vdwcomposite.build import composite
from ase_vdwcomposite.gui import CONFIG, config_for, gui_images, tag_colours
from ase_vdwcomposite.frames import read_frame, read_frames
from ase_vdwcomposite.plotting import label_colours, plot_structure, save_structure

R = 500.0


@pytest.fixture(scope="module")
def small():
    return composite([(4, 5), (4, 2)], radius=R, fraction=0.25, seed=7)


def test_trajectory_round_trip_with_plain_ase(small, tmp_path):
    path = tmp_path / "run.traj"
    with Trajectory(path, "w") as traj:
        traj.write(small)
        moved = small.copy()
        moved.set_positions(moved.positions + [100.0, 0.0, 0.0])
        traj.write(moved)
    frames = read(path, index=":")  # plain ASE, no package code involved in reading
    assert len(frames) == 2 and frames[0].constraints == []
    back = frames[1]
    assert np.array_equal(back.get_tags(), small.get_tags())
    assert back.info["radius"] == R and back.info["seed"] == small.info["seed"]
    assert back.info["builder"]["mixture"] == [[4, 5], [4, 2]]
    con = RigidAggregates.attach(back)
    assert back.constraints == [con]
    assert con.get_removed_dof(back) == small.constraints[0].get_removed_dof(small)
    assert all(isinstance(f.constraints[0], RigidAggregates) for f in read_frames(path))
    assert isinstance(read_frame(path).constraints[0], RigidAggregates)


def test_ase_optimiser_trajectory_with_the_constraint(small, tmp_path):
    atoms = small.copy()
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    path = tmp_path / "opt.traj"
    # append mode re-reads frame 0: would crash with a third-party todict (docs/model.md §13)
    with FIRE(atoms, trajectory=str(path), logfile=None) as opt:
        opt.run(fmax=1e-6, steps=3)
    frames = read(path, index=":")
    assert len(frames) == 4
    assert frames[-1].get_potential_energy() == pytest.approx(atoms.get_potential_energy())


def test_ase_db_and_command_line_readers(small, tmp_path):
    import ase.db
    path = tmp_path / "run.traj"
    write(path, small)
    db = ase.db.connect(tmp_path / "runs.db")
    with pytest.raises(AttributeError, match="atoms.set_constraint"):
        db.write(small)  # the constraint cannot be stored: the error says what to do
    db.write(read(path))
    row = db.get(id=1)
    assert row.natoms == len(small)
    out = subprocess.run([sys.executable, "-m", "ase", "db", str(tmp_path / "runs.db")],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "C" in out.stdout
    out = subprocess.run([sys.executable, "-m", "ase", "gui", "-t", "-g", "i,e", str(path)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


OLD_GUI = pytest.mark.skipif(
    tuple(int(x) for x in __import__("ase").__version__.split(".")[:2]) < (3, 30),
    reason="ase gui takes a configuration file from ase 3.30 (the package refuses older)")


@OLD_GUI
def test_gui_configuration_gives_true_radius(small, tmp_path):
    path = tmp_path / "run.traj"
    write(path, small)
    images = gui_images([path], CONFIG)
    assert np.allclose(images.get_radii(images[0]), R)
    other = config_for(123.0, tmp_path)
    assert np.allclose(gui_images([path], other).get_radii(images[0]), 123.0)
    assert config_for(500.0) == CONFIG
    cols = tag_colours(50)
    assert len(cols) == 50 and cols[0] != cols[1]


@OLD_GUI
def test_gui_config_skips_the_slow_cell_outline_and_view_without_display_says_so(small,
                                                                                   tmp_path):
    from ase_vdwcomposite.gui import read_config
    assert read_config(CONFIG).parser["gui"].getboolean("show_unit_cell") is False
    path = tmp_path / "run.traj"
    write(path, small)
    env = {k: v for k, v in __import__("os").environ.items() if k != "DISPLAY"}
    out = subprocess.run([sys.executable, "-m", "ase_vdwcomposite.cli", "view", str(path)],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 2 and "Traceback" not in out.stderr  # an error, as documented
    assert out.stderr.count("\n") == 1 and "cannot open a window" in out.stderr


def covered(img):
    """Pixels darker than half grey: discs drawn black on white, so anti-aliased edge pixels
    count half on average."""
    return img[..., :3].sum(axis=2) < 1.5


def coverage(png):
    import matplotlib.image as mpimg
    return covered(mpimg.imread(png)).mean()


def test_png_with_true_radii_covers_the_area_fraction(tmp_path):
    atoms = composite([(25, 15), (25, 5)], radius=R, fraction=0.30, seed=2)
    atoms.wrap()
    png = tmp_path / "frame.png"
    write(png, atoms, radii=np.full(len(atoms), R), colors=["k"] * len(atoms), show_unit_cell=0,
          maxwidth=1000)
    lo = atoms.positions.min(axis=0) - R
    hi = atoms.positions.max(axis=0) + R
    expect = len(atoms) * np.pi * R**2 / ((hi - lo)[0] * (hi - lo)[1])
    assert coverage(png) == pytest.approx(expect, rel=0.1)
    # ASE's default covalent radius would cover almost nothing
    write(tmp_path / "dots.png", atoms, colors=["k"] * len(atoms), show_unit_cell=0,
          maxwidth=1000)
    assert coverage(tmp_path / "dots.png") < 0.05


def test_plot_structure_draws_discs_at_true_size(tmp_path):
    import matplotlib.pyplot as plt
    atoms = composite([(25, 15), (25, 5)], radius=R, fraction=0.30, seed=2)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_axes((0, 0, 1, 1))  # the axes, limited to the cell, fill the picture
    plot_structure(atoms, ax=ax, cell=False, edgecolour="none",
                   colours=np.zeros((len(atoms), 3)))
    ax.axis("off")
    fig.savefig(tmp_path / "s.png", dpi=150)
    plt.close(fig)
    assert coverage(tmp_path / "s.png") == pytest.approx(0.30, abs=0.01)
    save_structure(atoms, tmp_path / "s.pdf")
    assert (tmp_path / "s.pdf").stat().st_size > 1000
    assert len(np.unique(label_colours(atoms.get_tags()), axis=0)) == 20
    with pytest.raises(ValueError, match="2D"):
        plot_structure(composite([(2, 3)], radius=R, fraction=0.05, dim=3, seed=1))
