"""Strain protocols: deformation gradients, rigid cell deformation, protocols as data, the
runner (frames, a bond chain against the closed form), bit-identical resume after kill -9 and
after a truncated frame, the CLI."""
import io
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from ase import Atoms
from ase.io import Trajectory, write
from conftest import intra_distances

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, minimise
from ase_vdwcomposite.analysis import analyze_trajectory
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.calculators.bonds import DEFAULT_BOND_AREA, BondState, create_bonds
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.cli import main
from ase_vdwcomposite.neighbours import NeighbourList
from ase_vdwcomposite.potentials.prony import Prony
from ase_vdwcomposite.protocols.deformation import (Deformation, JammedError, biaxial, deform,
                                                    deformed_cell, isochoric_uniaxial,
                                                    simple_shear, uniaxial)
from ase_vdwcomposite.protocols.response import predictor
from ase_vdwcomposite.frames import read_frame, read_traj_frame, readable_frames
from ase_vdwcomposite.protocols import Protocol, hold, ramp, resume_strain, run_strain

ROOT = Path(__file__).resolve().parents[1]
SMALL = Protocol((ramp(0.2, 3), hold(3), ramp(0.0, 3), hold(3)), dt=1.0)
CALC = dict(cutoff=4000.0)


# --- deformation gradients ----------------------------------------------------------------------
def test_deformation_gradient_presets():
    for dim in (2, 3):
        f = isochoric_uniaxial(1.5, dim)
        assert f[0, 0] == 1.5 and np.linalg.det(f) == pytest.approx(1.0, rel=1e-15)
        assert np.count_nonzero(f - np.diag(np.diag(f))) == 0
    assert np.allclose(isochoric_uniaxial(1.5, 3), np.diag([1.5, 1.5**-0.5, 1.5**-0.5]))
    assert np.allclose(uniaxial(1.1, 0.5, 3), np.diag([1.1, 0.95, 0.95]))
    assert np.allclose(uniaxial(1.1, 0.0, 2), np.diag([1.1, 1.0]))
    assert np.allclose(biaxial(1.2, dim=3), np.diag([1.2, 1.2, 1.0]))
    assert np.allclose(biaxial(1.2, 0.9), np.diag([1.2, 0.9]))
    sh = simple_shear(0.3, 2)
    assert np.allclose(sh @ [0.0, 1.0], [0.3, 1.0])
    lin = Deformation("linear", matrix=((0.0, 0.3), (0.0, 0.0)))
    assert np.allclose(lin.gradient(1.0, 2), sh)
    assert Deformation.fromdict(lin.todict()) == lin
    assert np.allclose(Deformation("biaxial", ratio=-0.5).gradient(0.2, 2), np.diag([1.2, 0.9]))
    cell = np.diag([100.0, 200.0, 10.0])
    assert np.allclose(deformed_cell(cell, sh), [[100, 0, 0], [60, 200, 0], [0, 0, 10]])
    with pytest.raises(ValueError, match="stretch"):
        isochoric_uniaxial(-1.0)
    with pytest.raises(ValueError, match="lateral"):
        uniaxial(3.0, 0.6)
    with pytest.raises(ValueError, match="mode"):
        Deformation("twist")
    with pytest.raises(ValueError, match="matrix"):
        Deformation("linear")


@pytest.fixture(scope="module")
def contacts():
    """Aggregates in van der Waals contact (equilibrated)."""
    atoms = random_composite([5, 4, 4, 3, 3, 2, 2, 1], area_fraction=0.3, seed=1, min_gap=5.0)
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(**CALC)
    minimise(atoms, gtol=1e-3)
    return atoms


def close_gaps(atoms, reach=50.0):
    s = Scene.from_atoms(atoms)
    nl = NeighbourList(1000.0 + reach, 0.0, 1000.0)
    nl.update(s.positions, s.cell, s.pbc, s.tags)
    D = s.positions[nl.j_p] - s.positions[nl.i_p] + nl.S_p @ s.cell
    keys = [(int(i), int(j), tuple(S)) for i, j, S in zip(nl.i_p, nl.j_p, nl.S_p.tolist())]
    return dict(zip(keys, np.linalg.norm(D, axis=1) - 1000.0))


def test_deform_moves_centres_with_the_cell_keeps_orientations_and_never_overlaps(contacts):
    base = contacts
    atoms = base.copy()
    RigidAggregates.attach(atoms)
    g0 = close_gaps(atoms)
    assert min(g0.values()) < 3.0  # aggregates in vdW contact
    con = atoms.constraints[0]
    c0, r0 = con.poses(atoms)
    shape0 = intra_distances(atoms)
    f = isochoric_uniaxial(1.05, 2)
    cell = deformed_cell(atoms.cell.array, f)
    plain = atoms.copy()
    RigidAggregates.attach(plain).set_cell(plain, cell)
    assert min(close_gaps(plain).values()) < 0  # the affine move alone overlaps contacts
    sep = deform(atoms, cell, floor=1.93)
    assert sep.pairs > 0 and sep.min_gap > 0
    assert np.array_equal(atoms.cell.array, cell)
    g1 = close_gaps(atoms)
    for key, g in g1.items():
        assert g >= 0.5 * min(g0.get(key, np.inf), 1.93) - 1e-8, key
    c1, r1 = con.poses(atoms)
    assert np.abs(intra_distances(atoms) - shape0).max() < 1e-8  # rigid
    assert np.allclose(r1, r0, atol=1e-12)  # orientations kept
    # centres: affine (fractional coordinates kept) up to the separation translations
    frac0 = c0 @ np.linalg.inv(np.array(plain.cell)[:2, :2] @ np.linalg.inv(f.T))
    frac1 = c1 @ np.linalg.inv(cell[:2, :2])
    moved = np.linalg.norm((frac1 - frac0) @ cell[:2, :2], axis=1)
    assert moved.max() <= sep.max_shift + 1e-8 and (moved < 1e-8).sum() >= 1
    # deterministic
    again = base.copy()
    RigidAggregates.attach(again)
    deform(again, cell, floor=1.93)
    assert np.array_equal(again.positions, atoms.positions)


@pytest.mark.slow
def test_deform_splits_a_jammed_step_and_relaxes_between_the_halves(contacts):
    base = contacts
    cell = deformed_cell(base.cell.array, isochoric_uniaxial(1.1, 2))
    atoms = base.copy()
    RigidAggregates.attach(atoms)
    with pytest.raises(JammedError):  # two sweeps are not enough for this step
        deform(atoms, cell, floor=1.93, max_sweeps=2)
    assert np.array_equal(atoms.positions, base.positions)  # restored
    assert np.array_equal(atoms.cell.array, base.cell.array)
    atoms.calc = CompositeCalculator(**CALC)
    calls = []

    def relax(a):
        calls.append(minimise(a, gtol=0.1))
        return calls[-1]

    sep = deform(atoms, cell, floor=1.93, max_sweeps=2, relax=relax)
    assert sep.increments > 1 and sep.relaxations == sep.increments - 1 == len(calls)
    assert sep.last_relaxation is calls[-1]  # (named in the error of a step that still jams)
    assert np.array_equal(atoms.cell.array, cell) and sep.min_gap > 0
    assert min(close_gaps(atoms).values()) > 0
    assert minimise(atoms, gtol=0.1).converged  # a valid start for the minimiser


def test_a_jammed_step_names_the_pair_farthest_below_its_target_gap(contacts):
    """With no sweeps allowed the first pair the affine move pushed too close jams the step:
    the error names the pair of the moved pose that lies farthest below its target
    (SLACK × min(its gap before, floor)), with its aggregates, gap and target."""
    cell = deformed_cell(contacts.cell.array, isochoric_uniaxial(1.1, 2))
    atoms = contacts.copy()
    con = RigidAggregates.attach(atoms)
    with pytest.raises(JammedError) as info:
        deform(atoms, cell, floor=1.93, max_sweeps=0)
    m = re.search(r"(\d+) pair\(s\) below their target gap; the farthest, particles (\d+) and "
                  r"(\d+) \(aggregates (\d+) and (\d+)\), at a gap of (\S+) Å against (\S+) Å "
                  r"in an increment of 2\^-0 of the step$", str(info.value))
    assert m, str(info.value)
    nbad, i, j, a, b = (int(x) for x in m.groups()[:5])
    gap, target = float(m.group(6)), float(m.group(7))
    before = close_gaps(contacts)
    moved = contacts.copy()
    RigidAggregates.attach(moved).set_cell(moved, cell)
    after = close_gaps(moved)
    short = {k: 0.5 * min(before.get(k, np.inf), 1.93) - g for k, g in after.items()}
    worst = max(short, key=short.get)
    assert worst[:2] == (i, j) and (a, b) == (con.bodies.agg_n[i], con.bodies.agg_n[j]) and a != b
    assert gap == pytest.approx(after[worst], abs=2e-3)
    assert target == pytest.approx(0.5 * min(before.get(worst, np.inf), 1.93), abs=2e-3)
    assert nbad == sum(v > 1e-9 for v in short.values())


def test_linear_response_predicts_the_equilibrium_in_the_deformed_cell(contacts):
    """The predicted pose differs from the minimum in the new cell by the second order of the
    strain increment; the affine move alone by the first."""
    atoms = contacts.copy()
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(**CALC)
    minimise(atoms, gtol=1e-9)
    state = create_bonds(atoms, horizon=3000.0, dt=1.0)
    atoms.calc = CompositeCalculator(bonds=state, **CALC)
    assert minimise(atoms, gtol=1e-9).nit == 0  # fresh bonds: still the minimum
    pos0 = atoms.positions.copy()
    errors = {}
    for eps in (2e-4, 1e-4):
        cell = deformed_cell(contacts.cell.array, isochoric_uniaxial(1.0 + eps, 2))
        work = atoms.copy()
        RigidAggregates.attach(work)
        work.calc = CompositeCalculator(bonds=state, **CALC)
        apply = predictor(work, cell)
        assert np.array_equal(work.positions, pos0)  # the response leaves the atoms alone
        work.constraints[0].set_cell(work, cell)
        affine = work.positions.copy()
        apply(work)
        predicted = work.positions.copy()
        assert not np.array_equal(predicted, affine)
        res = minimise(work, gtol=1e-9)
        assert res.converged
        exact = work.positions
        errors[eps] = (np.abs(predicted - exact).max(), np.abs(affine - exact).max())
    for eps, (pred, aff) in errors.items():
        assert pred < 0.05 * aff, (eps, pred, aff)
    # first order against second order in the increment
    assert errors[2e-4][1] / errors[1e-4][1] == pytest.approx(2.0, rel=0.1)
    assert errors[2e-4][0] / errors[1e-4][0] > 3.0


def test_a_ramp_step_with_the_predictor_reaches_a_verified_minimum_without_overlap(contacts):
    atoms = contacts.copy()
    RigidAggregates.attach(atoms)
    state = create_bonds(atoms, horizon=3000.0, dt=1.0)
    atoms.calc = CompositeCalculator(bonds=state, **CALC)
    cell = deformed_cell(contacts.cell.array, isochoric_uniaxial(1.05, 2))
    sep = deform(atoms, cell, floor=1.93, relax=lambda a: minimise(a, gtol=0.1),
                 predict=predictor)
    assert sep.predicted == sep.increments >= 1 and sep.min_gap > 0
    assert np.array_equal(atoms.cell.array, cell)
    assert min(close_gaps(atoms).values()) > 0
    assert minimise(atoms, gtol=1e-3).converged


# --- protocols ---------------------------------------------------------------------------------
def test_paper_protocol_and_specs():
    p = Protocol.paper()
    assert p.nsteps == 280 and p.dt == 1.0 and p.deformation.mode == "isochoric"
    s = p.strains()
    assert s[0] == 0 and s[1] == 0.025 and s[20] == 0.5 and s[140] == 0.5 and s[160] == 0.0
    assert s[280] == 0.0 and np.all(np.diff(s[:21]) > 0)
    assert np.allclose(p.gradient(20, 2), np.diag([1.5, 1 / 1.5]))
    assert p.time(280) == 280.0
    q = Protocol.parse("ramp:0.5:20,hold:120,ramp:0:20,hold:120")
    assert q.todict() == p.todict() and Protocol.fromdict(p.todict()) == p
    assert Protocol.parse("paper", dt=2.0).dt == 2.0
    with pytest.raises(ValueError, match="segment"):
        Protocol.parse("ramp:0.5")
    with pytest.raises(ValueError, match="dt"):
        Protocol((hold(2),), dt=0.0)
    with pytest.raises(ValueError, match="steps"):
        hold(0)


def test_the_strain_of_a_step_is_the_entry_of_the_protocols_strains():
    """strain(k) (what a step reads from the protocol it rebuilt from its frame) is strains()[k]
    to the bit, on ramps of every length, holds, and steps counted from the end."""
    for p in (Protocol.paper(), SMALL, Protocol.parse(
            "ramp:0.37:7,hold:3,ramp:0.1:13,ramp:-0.29:11,hold:5,ramp:0:9,ramp:0.3:1")):
        s = p.strains()
        got = np.array([p.strain(k) for k in range(p.nsteps + 1)])
        assert got.tobytes() == s.tobytes()
        assert p.strain(-1) == s[-1] and p.strain(-p.nsteps - 1) == 0.0
        with pytest.raises(IndexError):
            p.strain(p.nsteps + 1)


# --- the runner --------------------------------------------------------------------------------
def chain():
    """Two particles along x, bonded directly and through the periodic image: a bond chain
    stretched by exactly the applied strain (vdW out of range)."""
    atoms = Atoms("C2", positions=[[0, 0, 0], [3000, 0, 0]], cell=[6000, 40000, 1000],
                  pbc=(True, True, False), tags=[0, 1])
    atoms.info["radius"] = 500.0
    return atoms


def test_bond_chain_follows_the_closed_form_through_the_runner(tmp_path):
    # released to 35 % only: the bonds stay in tension (a compressed straight chain is a saddle
    # that the minimiser leaves by buckling, test_minimise.py); gtol 1e-12: the chain's
    # affine move is its exact equilibrium, and the predictor's central difference leaves it
    # ~1e-12 relative off it (far below the default gtol) — polished away here
    prony = Prony.from_mpa(1.0, (10.0, 3.0), (1.0, 30.0))
    prot = Protocol((ramp(0.5, 4), hold(6), ramp(0.35, 4), hold(6)))
    out = io.StringIO()
    res = run_strain(chain(), tmp_path / "chain.traj", prot, horizon=3000.5, prony=prony,
                     calculator=dict(cutoff=2500.0), progress=out, gtol=1e-12)
    assert res.complete and res.frames == 21
    assert out.getvalue().count("\n") >= 21 and re.search(r"step\s+20/20", out.getvalue())
    assert out.getvalue().count("'pushed N'") == 1  # the log explains its columns once
    frames = [read_frame(tmp_path / "chain.traj", k, rigid=False, state=True) for k in range(21)]
    t = np.array([f.info["time"] for f in frames])
    assert np.array_equal(t, np.arange(21.0))
    exact = prony.piecewise_linear_stress(t, [0, 4, 10, 14, 20], [0, 0.5, 0.5, 0.35, 0.35])
    assert (exact[1:] > 0).all()
    total = np.array([f.info["bond_stress_sum"] for f in frames])
    assert frames[0].info["nbonds"] == 2
    assert np.max(np.abs(total - 2 * np.abs(exact))) < 1e-12 * np.abs(exact).max()
    for f, sig in zip(frames, exact):
        st = BondState.fromdict(f.info["bonds"])
        assert np.allclose(st.stress(), sig, rtol=1e-12, atol=1e-12 * np.abs(exact).max())
        lam = f.info["stretch"]
        assert np.allclose(st.eps_b, lam - 1, rtol=0, atol=1e-13)
        # virial stress: two bonds of length 3000 λ along x carrying a_b σ each
        vol = f.get_volume()
        xx = 2 * DEFAULT_BOND_AREA * sig * 3000 * lam / vol
        assert f.get_stress()[0] == pytest.approx(xx, rel=1e-11, abs=1e-12 * abs(
            2 * DEFAULT_BOND_AREA * exact).max() * 3000 * 1.5 / vol)
        assert f.info["elastic_energy"] == pytest.approx(
            2 * 0.5 * sig * (lam - 1) * 3000 * DEFAULT_BOND_AREA, rel=1e-11, abs=1e-20)


def test_a_3d_run_with_biaxial_strain(tmp_path):
    atoms = random_composite([4, 3, 3, 2, 1], area_fraction=0.15, dim=3, seed=4, min_gap=5.0)
    prot = Protocol((ramp(0.05, 2), hold(1)), dt=0.5, deformation=Deformation("biaxial",
                                                                              ratio=0.5))
    res = run_strain(atoms, tmp_path / "3d.traj", prot, calculator=CALC, progress=False)
    assert res.complete
    last = read_frame(tmp_path / "3d.traj", -1, rigid=False, state=True)
    first = read_frame(tmp_path / "3d.traj", 0, rigid=False, state=True)
    assert last.info["time"] == 1.5 and BondState.fromdict(last.info["bonds"]).dim == 3
    assert np.allclose(last.cell.array, first.cell.array @ np.diag([1.05, 1.025, 1.0]))
    assert last.info["bond_stress_sum"] > 0 and np.all(np.isfinite(last.get_stress()))


def frames_equal(path_a, path_b, skip=("minimise_time",)):
    """Every frame bit for bit: positions, cell, calculator results and info (but ``skip``)."""
    def eq(x, y, key):
        if isinstance(x, dict):
            assert set(x) == set(y), key
            for k in x:
                eq(x[k], y[k], f"{key}/{k}")
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), key
        else:
            assert type(x) is type(y) and (x == y or (x != x and y != y)), (key, x, y)

    with Trajectory(path_a) as A, Trajectory(path_b) as B:
        assert len(A) == len(B)
        for k in range(len(A)):  # with the state (bond arrays, settings) of every frame
            a, b = read_traj_frame(A, k), read_traj_frame(B, k)
            assert a.positions.tobytes() == b.positions.tobytes(), k
            assert a.cell.array.tobytes() == b.cell.array.tobytes(), k
            assert set(a.info) == set(b.info), k
            for key in a.info:
                if key not in skip:
                    eq(a.info[key], b.info[key], f"frame {k}: {key}")
            assert set(a.calc.results) == set(b.calc.results)
            for key, v in a.calc.results.items():
                assert np.asarray(v).tobytes() == np.asarray(b.calc.results[key]).tobytes(), key
    return True


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of SMALL on a small composite (and its structure file)."""
    d = tmp_path_factory.mktemp("strain")
    atoms = random_composite([5, 4, 3, 3, 2, 2, 1, 1], area_fraction=0.3, seed=2, min_gap=5.0)
    write(d / "structure.traj", atoms)
    run_strain(atoms, d / "ref.traj", SMALL, calculator=CALC, progress=False)
    return d, atoms


def test_frames_hold_the_protocol_measures_and_state(reference):
    d, atoms = reference
    frames = [read_frame(d / "ref.traj", k, rigid=False, state=True)
              for k in range(readable_frames(d / "ref.traj"))]
    assert len(frames) == SMALL.nsteps + 1
    assert [f.info["step"] for f in frames] == list(range(SMALL.nsteps + 1))
    assert np.allclose([f.info["strain"] for f in frames], SMALL.strains())
    first, peak = frames[0], frames[3]
    assert first.info["bond_stress_sum"] == 0.0 and first.info["converged"]
    assert peak.info["stretch"] == pytest.approx(1.2)
    assert np.allclose(peak.cell.array[:2, :2], np.diag([1.2, 1 / 1.2]) @ first.cell.array[:2, :2])
    for f in frames[1:]:
        i = f.info
        assert i["converged"] and i["gradient_norm"] <= 1e-3 and i["gtol"] == 1e-3
        assert f.get_potential_energy() == pytest.approx(i["energy_vdw"] + i["energy_bonds"])
        st = BondState.fromdict(i["bonds"])
        assert st.time == i["time"] and st.nbonds == i["nbonds"] > 0
        assert i["bond_stress_sum"] == pytest.approx(np.abs(st.stress()).sum(), rel=1e-12)
        assert i["elastic_energy"] == pytest.approx(st.elastic_energy(), rel=1e-10)
        assert f.get_stress().shape == (6,) and f.get_forces().shape == (len(atoms), 3)
    # stress relaxes during the holds
    s = [f.info["bond_stress_sum"] for f in frames]
    assert s[3] > s[4] > s[5] > s[6]
    # the network analysis reads the run
    table = analyze_trajectory(d / "ref.traj")
    assert np.allclose(table["time"], np.arange(SMALL.nsteps + 1))
    assert np.allclose(table["bond_stress_sum"], s) and np.allclose(table["strain"], SMALL.strains())


def test_resume_in_chunks_is_bit_identical(reference, tmp_path):
    d, atoms = reference
    path = tmp_path / "chunks.traj"
    r = run_strain(atoms, path, SMALL, calculator=CALC, progress=False, stop_after=4)
    assert not r.complete and r.frames == 5
    with pytest.raises(FileExistsError, match="resume"):
        run_strain(atoms, path, SMALL, calculator=CALC, progress=False)
    with pytest.raises(ValueError, match="other settings"):
        run_strain(atoms, path, SMALL, calculator=CALC, progress=False, resume=True, gtol=0.02)
    run_strain(atoms, path, SMALL, calculator=CALC, progress=False, resume=True, stop_after=7)
    r = resume_strain(path, progress=False)
    assert r.complete and r.frames == SMALL.nsteps + 1 and r.steps_run == SMALL.nsteps - 7
    assert frames_equal(d / "ref.traj", path)
    assert resume_strain(path, progress=False).steps_run == 0


def test_truncated_last_frame_is_dropped_with_a_warning(reference, tmp_path):
    d, _ = reference
    path = tmp_path / "cut.traj"
    path.write_bytes((d / "ref.traj").read_bytes())
    size = path.stat().st_size
    os.truncate(path, size - 2000)  # part of the last frame's data is gone
    with pytest.warns(RuntimeWarning, match="dropped 1 unreadable"):
        assert readable_frames(path) == SMALL.nsteps
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert readable_frames(path) == SMALL.nsteps  # repaired: no warning any more
    assert resume_strain(path, progress=False).steps_run == 1
    assert frames_equal(d / "ref.traj", path)


def _frames_in(path):
    try:
        with Trajectory(str(path)) as t:
            return len(t)
    except Exception:
        return 0


def test_resume_refuses_files_that_are_not_strain_runs(reference, tmp_path):
    d, _ = reference
    before = (d / "structure.traj").read_bytes()
    with pytest.raises(ValueError, match="not a strain-run"):
        resume_strain(d / "structure.traj", progress=False)
    assert (d / "structure.traj").read_bytes() == before  # nothing "repaired"
    with pytest.raises(ValueError, match="no frames"):
        resume_strain(tmp_path / "missing.traj", progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("after", [3, 7])
def test_kill_9_then_resume_gives_the_uninterrupted_frames(reference, tmp_path, after):
    d, _ = reference
    path = tmp_path / "killed.traj"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "ase_vdwcomposite.cli", "strain", str(d / "structure.traj"),
           "-o", str(path), "--protocol", "ramp:0.2:3,hold:3,ramp:0:3,hold:3",
           "--cutoff", "4000", "-q"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while _frames_in(path) < after and proc.poll() is None and time.time() - t0 < 60:
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n = _frames_in(path)
    assert proc.returncode == -signal.SIGKILL and 0 < n <= SMALL.nsteps, (proc.returncode, n)
    out = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert frames_equal(d / "ref.traj", path)


def test_cli_builds_runs_and_resumes(tmp_path, capsys):
    path = tmp_path / "cli.traj"
    args = ["strain", "--build", "0.3", "--mixture", "4x4,4x2", "--seed", "3", "--steps",
            "1,1,1,1", "-o", str(path), "--cutoff", "4000", "--horizon", "2500"]
    assert main(args + ["--stop-after", "2"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"step\s+2/4", err) and "partial" in err
    assert main(["strain", "-o", str(path), "--resume"]) == 0
    assert "complete" in capsys.readouterr().err
    with Trajectory(path) as t:
        assert len(t) == 5 and t[0].info["seed"] == 3
    bonds = read_frame(path, 0, rigid=False, state=True).info["bonds"]
    assert BondState.fromdict(bonds).horizon == 2500.0
    assert main(args) == 2  # exists, no --resume
    assert "resume" in capsys.readouterr().err
    assert main(["strain", "-o", str(tmp_path / "x.traj")]) == 2
    assert "STRUCTURE" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["strain", "--build", "0.3", "--steps", "1,2"])
