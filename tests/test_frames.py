"""Strain-run frames (``ase_vdwcomposite/frames.py``): field names that do not collide with
ASE's, the step's state stored binary beside the atoms, and round trips through ``.traj``,
extxyz and an ``ase db`` read with plain ASE, without warnings; format-1 files still read."""
import warnings

import numpy as np
import pytest
from ase.calculators.calculator import all_properties
from ase.db import connect
from ase.io import Trajectory, read, write

from ase_vdwcomposite import BondState, RigidAggregates, frames
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.frames import read_frame
from ase_vdwcomposite.protocols import (Protocol, RunSettings, hold, ramp, run_strain,
                                        step_frame)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("frames") / "run.traj"
    atoms = random_composite([5, 4, 3, 3, 2, 2, 1, 1], area_fraction=0.3, seed=2, min_gap=5.0)
    run_strain(atoms, path, Protocol((ramp(0.1, 2), hold(2))), calculator=dict(cutoff=4000.0),
               progress=False)
    return path


def same_frame(a, b, keys, atol=0.0):
    """Equal frames (positions and forces to ``atol`` Å, eV/Å: extxyz prints 8 decimals)."""
    assert np.allclose(a.positions, b.positions, rtol=0, atol=atol)
    assert np.allclose(a.cell, b.cell, rtol=0, atol=atol)
    assert np.array_equal(a.pbc, b.pbc) and np.array_equal(a.get_tags(), b.get_tags())
    for key in keys:
        va, vb = a.info[key], b.info[key]
        assert np.array_equal(np.asarray(va), np.asarray(vb)), key
    for prop in ("energy", "stress"):
        assert np.allclose(a.calc.results[prop], b.calc.results[prop], rtol=1e-15 if atol
                           else 0, atol=0), prop
    assert np.allclose(a.calc.results["forces"], b.calc.results["forces"], rtol=0, atol=atol)


def test_info_fields_are_defined_once_and_never_collide_with_ase_properties(run):
    assert not set(frames.FIELDS) & set(all_properties)
    assert not set(frames.STATE_KEYS) & set(all_properties)
    plain = read(run, ":")  # plain ASE: the step's scalars, not its state
    assert len(plain) == 5
    for f in plain:
        assert set(frames.FIELDS) <= set(f.info) and not set(frames.STATE_KEYS) & set(f.info)
        assert "stress" not in f.info and f.get_stress().shape == (6,)
    assert plain[0].info["bond_stress_sum"] == 0.0 and plain[2].info["bond_stress_sum"] > 0


def test_the_state_is_binary_beside_the_atoms_and_reads_back_exactly(run):
    with Trajectory(str(run)) as traj:
        item = traj.backend[3]
        assert "strain" in item and "info" in item
        assert "bonds" not in item.info and "strain_run" not in item.info
        state = frames.state_of(traj, 3)
    state_b = BondState.fromdict(state["bonds"])
    assert state_b.nbonds > 0 and state_b.i_b.dtype == np.int64
    settings = RunSettings.fromdict(state["strain_run"])
    assert settings.protocol.nsteps == 4 and settings.predictor
    # the step function of the read-back frame is the step the runner wrote
    again = step_frame(read_frame(run, 2, rigid=False, state=True), 3)
    written = read_frame(run, 3, rigid=False, state=True)
    same_frame(again, written, [k for k in frames.FIELDS if k != "minimise_time"])
    for key, value in written.info["bonds"].items():
        assert np.array_equal(np.asarray(value), np.asarray(again.info["bonds"][key])), key


def test_extxyz_round_trip_with_plain_ase_and_no_warnings(run, tmp_path):
    plain = read(run, ":")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write(tmp_path / "run.extxyz", plain)
        back = read(tmp_path / "run.extxyz", ":")
    for a, b in zip(plain, back):
        same_frame(a, b, frames.FIELDS, atol=1e-8)
    rigid = frames.read_frames(tmp_path / "run.extxyz")
    assert all(isinstance(f.constraints[0], RigidAggregates) for f in rigid)


def test_ase_db_round_trip(run, tmp_path):
    plain = read(run, ":")
    path = tmp_path / "run.db"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write(tmp_path / "ase.db", plain)  # ASE's own writer takes the frames too (no info)
        with connect(path) as db:
            ids = [frames.to_db(db, f, run="seed02") for f in plain]
    db = connect(path)
    row = db.get(id=ids[2])  # plain ASE reads the scalars as key-value pairs
    assert row.step == 2 and row.run == "seed02"
    assert row.bond_stress_sum == plain[2].info["bond_stress_sum"]
    assert np.array_equal(row.data["info"]["deformation_gradient"],
                          plain[2].info["deformation_gradient"])
    assert db.count("step>=1") == 4
    back = frames.read_frames(path)
    for a, b in zip(plain, back):
        same_frame(a, b, frames.FIELDS)
    assert back[0].info["units"] == plain[0].info["units"] == "Å, eV"


def test_format_1_frames_read_with_todays_names(run, tmp_path):
    """A frame written the old way (state as JSON in info, 'stress' for the bond stress)."""
    new = read_frame(run, 3, rigid=False, state=True)
    old = new.copy()
    old.calc = new.calc
    old.info["stress"] = old.info.pop("bond_stress_sum")
    old.info["strain_run"] = dict(old.info["strain_run"], format="ase_vdwcomposite.strain/1")
    path = tmp_path / "old.traj"
    with Trajectory(str(path), "w") as traj:
        traj.write(old)  # format 1: everything in info
    back = read_frame(path, 0, rigid=False, state=True)
    assert back.info["bond_stress_sum"] == new.info["bond_stress_sum"]
    assert RunSettings.fromdict(back.info["strain_run"]).gtol == \
        RunSettings.fromdict(new.info["strain_run"]).gtol
    assert frames.read_frames(path)[0].info["bond_stress_sum"] == new.info["bond_stress_sum"]


def test_a_failed_write_leaves_the_frame_with_its_state(run, tmp_path):
    frame = read_frame(run, 1, rigid=False, state=True)
    keys = list(frame.info)
    frame.info["strain_run"] = dict(frame.info["strain_run"], broken=object())  # not storable
    with Trajectory(str(tmp_path / "x.traj"), "w") as traj:
        with pytest.raises(Exception):
            frames.write(traj, frame)
    assert list(frame.info) == keys and "broken" in frame.info["strain_run"]
    assert isinstance(frame.info["bonds"], dict)
