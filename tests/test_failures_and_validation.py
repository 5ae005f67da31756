"""Every member finishes or says where it stopped, and bad input leaves nothing behind.

A failed member keeps its frames, the report names its step, time, strain, error and attempts
(retries only where a retry can change the outcome), the closing line of ``paper`` names only
files that exist; every command and public function refuses a bad setting in one line before
any work and before any file or folder is made.
"""
import re
from pathlib import Path
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from ase_vdwcomposite.cli import main
from ase_vdwcomposite.experiments import Experiment, Member, run_members
from ase_vdwcomposite.experiments._demo import count_and_fail
from ase_vdwcomposite.experiments.ensemble import retryable
from ase_vdwcomposite.experiments.paper import run_experiment
from ase_vdwcomposite.experiments.runs import StrainCase, strain_member
from ase_vdwcomposite.protocols import runner
from ase_vdwcomposite.protocols.deformation import JammedError
from ase_vdwcomposite.protocols import Protocol, readable_frames, run_strain
from ase_vdwcomposite.testing import find_row

REAL_STEP_FRAME = runner.step_frame
#: A small strain case: 12 aggregates, 6 steps (a member runs in about a second).
SMALL_CASE = {"mixture": ((4, 4), (4, 2)), "cutoff": 4000.0, "horizon": 2500.0}
STEPS = (1, 2, 1, 2)


def jam_at(monkeypatch, step, seeds=(2,), error=JammedError, times=None):
    """Make step ``step`` of the runs of ``seeds`` raise ``error`` (every time, or the first
    ``times`` times); the members run in this process (``workers=1``)."""
    real = REAL_STEP_FRAME
    count = [0]

    def step_frame(frame, k=None):
        if k == step and frame.info.get("seed") in seeds and (times is None or count[0] < times):
            count[0] += 1
            raise error("deform: pairs still too close (planned)")
        return real(frame, k)

    monkeypatch.setattr(runner, "step_frame", step_frame)
    return count


def small(tmp_path, seeds=(1, 2), **kw):
    return Experiment("strain", out=tmp_path, fractions=(0.30,), seeds=seeds, steps=STEPS,
                      workers=1, progress=False, case=dict(SMALL_CASE), **kw)


# --- the retry rule ----------------------------------------------------------------------------
class KilledWorker(Exception):
    """Stands in for distributed's KilledWorker (matched by name)."""


def test_retryable_only_where_a_retry_can_change_the_outcome():
    for exc in (BrokenProcessPool("died"), KilledWorker("killed"), MemoryError(),
                OSError(5, "I/O error"), ConnectionError("reset"), TimeoutError("slow")):
        assert retryable(exc), exc
    for exc in (ValueError("bad"), JammedError("jam"), RuntimeError("minimiser"),
                TypeError("x"), FileNotFoundError("x"), FileExistsError("x"),
                PermissionError("x"), ZeroDivisionError()):
        assert not retryable(exc), exc


@pytest.mark.parametrize("error, attempts", [("ValueError", 1), ("RuntimeError", 1),
                                             ("MemoryError", 3), ("OSError", 3)])
def test_retries_repeat_environmental_failures_only(tmp_path, error, attempts):
    calls = tmp_path / "calls"
    m = Member("m", count_and_fail, {"path": str(calls), "error": error}, tmp_path / "m.json")
    report = run_members([m], workers=1, retries=2, progress=False)
    assert report.attempts == {"m": attempts} and int(calls.read_text()) == attempts
    f = report.failures["m"]
    assert f["attempts"] == attempts and f["type"] == error and f["error"].startswith(error)
    tried = "not retried: a deterministic error" if attempts == 1 else f"failed {attempts} attempts"
    assert tried in report.failed["m"]


def test_run_members_help_and_docstring_state_the_rule(capsys):
    assert "deterministic error" in run_members.__doc__ and "OSError" in run_members.__doc__
    with pytest.raises(SystemExit):
        main(["paper", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert re.search(r"--retries RETRIES\s+retries of a member whose failure a retry can "
                     r"change", text) and "deterministic error" in text


# --- a failed member: frames kept, the report says where and how often -------------------------
def test_a_failed_member_keeps_its_frames_and_the_report_says_where_it_stopped(
        tmp_path, monkeypatch):
    jam_at(monkeypatch, 3)
    exp = small(tmp_path, retries=0)
    written = []
    path, failed = run_experiment(exp, written)
    (key,) = failed
    traj = tmp_path / "runs" / key.replace("/seed02", "/seed02.traj")
    assert key.endswith("/seed02") and traj.is_file()
    assert readable_frames(traj) == 3  # steps 0, 1, 2: everything up to the failure
    report = path.read_text()
    assert "retried, then left out" not in report
    header = find_row(report, "member")
    row = dict(zip(header, find_row(report, f"`{key}` (strain run)")))
    assert row["failed at"] == "step 3 of 6" and row["t (s)"] == "3" and row["strain"] == "0.5"
    assert row["frames kept"].startswith("3 (steps 0–2) in `runs/") and "rerun" in \
        row["frames kept"]
    assert row["error"] == "JammedError: deform: pairs still too close (planned)"
    assert row["attempts"].startswith("1 (not retried: a deterministic error")
    assert find_row(report, "0.30", "1")  # the phenomena row: the seed that finished
    assert all(p.exists() for p in written) and path in written
    # the rerun resumes the failed member from its frames: steps 3..6, not from 0
    monkeypatch.undo()
    case = StrainCase(0.30, steps=STEPS, **SMALL_CASE)
    done = strain_member(str(traj), case.todict(), 2)
    assert done["frames"] == 7 and done["steps_run"] == 4


def test_an_environmental_failure_is_retried_and_the_report_counts_the_attempts(
        tmp_path, monkeypatch):
    jam_at(monkeypatch, 2, error=MemoryError)
    path, failed = run_experiment(small(tmp_path, seeds=(2,), retries=2))
    (key,) = failed
    row = find_row(path.read_text(), f"`{key}` (strain run)")
    assert row[-1] == "3 (retried 2 times)" and row[1] == "step 2 of 6"
    # a retry that succeeds leaves nothing to report
    monkeypatch.undo()
    count = jam_at(monkeypatch, 2, error=MemoryError, times=1)
    path, failed = run_experiment(small(tmp_path / "again", seeds=(2,), retries=1))
    assert count[0] == 1 and not failed and "Failed members" not in path.read_text()


def test_paper_exit_status_report_and_a_closing_line_that_names_only_files_that_exist(
        tmp_path, monkeypatch, capsys):
    import ase_vdwcomposite.experiments.paper as paper

    real = paper.quick_or_full
    monkeypatch.setattr(paper, "quick_or_full",
                        lambda name, quick=False, **kw: real(name, quick, **(
                            kw | {"case": dict(kw["case"], **SMALL_CASE)})))
    jam_at(monkeypatch, 1, seeds=(1, 2))  # every member fails at its first step
    argv = ["paper", "strain", "--out", str(tmp_path), "--fractions", "0.30", "--seeds", "2",
            "--steps", "1,2,1,2", "--workers", "1", "--retries", "0", "-q"]
    assert main(argv) == 1
    line = capsys.readouterr().out.strip().splitlines()[-1]
    folder = tmp_path / "strain"
    assert "2 member(s) FAILED" in line and str(folder / "report.md") in line
    assert "CSV tables" not in line and "figures" not in line  # none were written
    assert not list(folder.glob("*.csv")) and not list(folder.glob("*.png"))
    assert "2 trajectories" in line  # their frame 0 each: the rerun resumes them
    report = (folder / "report.md").read_text()
    assert "No finished runs" in report and "Tables:" not in report
    rows = [r for r in (find_row(report, f"`{k}` (strain run)") for k in
                        [f"{StrainCase(0.30, steps=STEPS, **SMALL_CASE).key}/seed0{s}"
                         for s in (1, 2)]) if r]
    assert len(rows) == 2 and all(r[1] == "step 1 of 6" for r in rows)
    # the fixed rerun: status 0, and every file the closing line names exists
    monkeypatch.setattr(runner, "step_frame", REAL_STEP_FRAME)
    assert main(argv) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    figures = re.search(r"figures (.+?), CSV tables", line).group(1).split(", ")
    tables, where = re.search(r"CSV tables (.+?) in (\S+)/;", line).groups()
    named = [Path(f) for f in figures] + [Path(where) / t for t in tables.split(", ")]
    assert {p.name for p in named} >= {"strain.png", "ensemble_f0.30.csv"}
    assert all(p.is_file() for p in named), named


# --- bad input: refused in one line before any work, nothing left behind ----------------------
@pytest.fixture
def no_work(monkeypatch):
    """Building, minimising or analysing fails the test: a refusal must come before."""
    import ase_vdwcomposite.analysis.trajectory as trajectory
    import ase_vdwcomposite.build as build

    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the input was checked")

    monkeypatch.setattr(build, "composite", forbidden)
    monkeypatch.setattr(runner, "minimise", forbidden)
    monkeypatch.setattr(trajectory, "analyze_trajectory", forbidden)


def refused(argv, capsys):
    """Exit status and the one error line of ``vdwcomposite argv``."""
    status = main(argv)
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1, err
    assert "np.float64" not in err and "Traceback" not in err
    return err


BUILD = ["--build", "0.3", "--mixture", "4x4,4x2", "--seed", "3", "--steps", "1,1,1,1",
         "--cutoff", "4000", "-q"]


@pytest.mark.parametrize("extra, message", [
    (["--gtol", "0"], "--gtol must be a gradient norm > 0 eV/Å, got 0.0 eV/Å"),
    (["--gtol", "nan"], "--gtol must be a gradient norm > 0 eV/Å, got nan eV/Å"),
    (["--start-gtol=-1e-5"], "--start-gtol must be a gradient norm > 0 eV/Å, got -1e-05"),
    (["--maxiter", "0"], "--maxiter must be a whole number of iterations >= 1, got 0"),
    (["--method", "bogus"], "--method must be one of"),
    (["--horizon", "0"], "--horizon must be a bond horizon (centre distance) > 0 Å, got 0.0 Å"),
    (["--area", "-1"], "--area must be a bond cross-section > 0 Å², got -1.0 Å²"),
    (["--cutoff", "0"], "--cutoff must be a cutoff (centre distance) > 0 Å, got 0.0 Å"),
    (["--cutoff", "900"], "cutoff 900.0 Å must exceed the contact distance 2R = 1000.0 Å"),
    (["--dt", "0"], "--dt must be a time step > 0 s, got 0.0 s"),
    (["--strain", "-1.5"], "--strain must be a peak engineering strain > -1, got -1.5"),
    (["--mode", "uniaxial", "--poisson", "5"], "protocol step 1 (strain 0.5, uniaxial)"),
    (["--g-inf", "-1"], "--g-inf must be a modulus >= 0 MPa, got -1.0 MPa"),
    (["--terms", "10:0"], "a --terms relaxation time TAU must be a time > 0 s, got 0.0 s"),
    (["--stop-after", "-1"], "--stop-after must be a step number >= 0, got -1"),
    (["--radius", "0"], "--radius must be a particle radius > 0 Å, got 0.0 Å"),
    (["--seed", "-1"], "--seed must be a whole number >= 0, got -1"),
    (["--mixture", "0x4"], "--mixture 0x4: counts and sizes must be >= 1"),
    (["--no-equilibrate", "--start-gtol", "1e-5"], "--no-equilibrate leaves out"),
    (["--protocol", "ramp:0.5:2"], "--steps applies to --protocol paper only"),
])
def test_strain_refuses_a_bad_option_before_any_work_and_leaves_nothing(
        tmp_path, capsys, no_work, extra, message):
    out = tmp_path / "sub" / "run.traj"
    err = refused(["strain", *BUILD, *extra, "-o", str(out)], capsys)
    assert message in err
    assert not any(tmp_path.iterdir())  # no trajectory, no folder


def test_strain_options_for_another_input_are_refused(tmp_path, capsys, no_work):
    assert "applies to --build only" in refused(
        ["strain", str(tmp_path / "s.traj"), "--seed", "3", "-o", str(tmp_path / "r.traj")],
        capsys)
    assert "--strain applies to --protocol paper only" in refused(
        ["strain", *BUILD[:6], "--protocol", "ramp:0.5:2", "--strain", "0.3",
         "-o", str(tmp_path / "r.traj")], capsys)
    assert "no such file" in refused(["strain", str(tmp_path / "s.traj"), "-o",
                                      str(tmp_path / "r.traj")], capsys)
    assert not any(tmp_path.iterdir())


def test_a_refused_gtol_leaves_nothing_to_block_the_corrected_run_and_resume_names_both(
        tmp_path, capsys):
    out = tmp_path / "run.traj"
    refused(["strain", *BUILD, "--gtol", "0", "-o", str(out)], capsys)
    assert not out.exists()
    assert main(["strain", *BUILD, "--gtol", "1e-3", "-o", str(out), "--stop-after", "2"]) == 0
    assert readable_frames(out) == 3
    before = out.read_bytes()
    err = refused(["strain", "-o", str(out), "--resume", "--gtol", "0.01", "--horizon", "2000"],
                  capsys)
    assert f"--gtol 0.01 eV/Å differs from the stored gtol 0.001 eV/Å of {out}" in err
    assert f"--horizon 2000.0 Å differs from the stored horizon 3000.0 Å of {out}" in err
    err = refused(["strain", *BUILD[:6], "--seed", "4", "-o", str(out), "--resume"], capsys)
    assert f"--seed 4 differs from the stored seed 3 of {out}" in err
    assert out.read_bytes() == before  # refused: the file untouched
    # the same options, or none, continue the run
    assert main(["strain", *BUILD, "--gtol", "1e-3", "-o", str(out), "--resume"]) == 0
    assert readable_frames(out) == 5


@pytest.mark.parametrize("kw, error, message", [
    (dict(gtol=np.float64(0.0)), ValueError, "gtol must be a gradient norm > 0 eV/Å, got 0.0 eV/Å"),
    (dict(start_gtol=0.0), ValueError, "start_gtol must be a gradient norm > 0 eV/Å, got 0.0"),
    (dict(maxiter=0), ValueError, "maxiter must be a whole number of iterations >= 1, got 0"),
    (dict(method="bogus"), ValueError, "method must be one of"),
    (dict(horizon=np.float64(-1.0)), ValueError, "horizon must be a bond horizon"),
    (dict(area=0), ValueError, "area must be a bond cross-section > 0 Å², got 0 Å²"),
    (dict(calculator={"cutoff": 0.0}), ValueError, "cutoff must be a cutoff"),
    (dict(calculator={"cutof": 4000.0}), TypeError, "unknown CompositeCalculator parameter"),
    (dict(prony="paper"), TypeError, "prony must be a Prony series"),
    (dict(stop_after=-1), ValueError, "stop_after must be a step number >= 0, got -1"),
    (dict(equilibrate="yes"), TypeError, "equilibrate must be True or False"),
    (dict(protocol=Protocol.paper(-2.0, 1.0, (1, 1, 1, 1))), ValueError,
     "protocol step 1 (strain -2.0, isochoric): stretch must be a positive number"),
])
def test_run_strain_checks_every_setting_before_the_equilibration(
        tmp_path, no_work, kw, error, message):
    from ase_vdwcomposite.build.simple import random_composite

    atoms = random_composite([3, 2, 2, 1], area_fraction=0.3, seed=2, min_gap=5.0)
    kw = {"protocol": Protocol.paper(0.2, 1.0, (1, 1, 1, 1)), "progress": False} | kw
    with pytest.raises(error) as info:
        run_strain(atoms, tmp_path / "sub" / "run.traj", **kw)
    assert message in str(info.value) and "np.float64" not in str(info.value)
    assert not any(tmp_path.iterdir())


PAPER = ["--fractions", "0.30", "--seeds", "1", "--steps", "1,1,1,1", "-q"]


@pytest.mark.parametrize("argv, message", [
    (["strain", "--cutoff", "0"], "--cutoff must be a cutoff (centre distance) > 0 Å, got 0.0 Å"),
    (["strain", "--gtol", "0"], "gtol must be a gradient norm > 0 eV/Å, got 0.0 eV/Å"),
    (["strain", "--start-gtol", "0"], "--start-gtol must be a gradient norm > 0 eV/Å"),
    (["strain", "--horizon", "-5"], "horizon must be a bond horizon"),
    (["strain", "--area", "0"], "area must be a bond cross-section > 0 Å², got 0.0 Å²"),
    (["strain", "--method", "bogus"], "method must be one of"),
    (["strain", "--peak-strain", "-2"], "--peak-strain must be a peak engineering strain > -1"),
    (["strain", "--retries", "-1"], "retries must be a whole number >= 0, got -1"),
    (["strain", "--workers", "0"], "workers must be a whole number >= 1 (processes), got 0"),
    (["strain", "--steps", "1,0,1,1"], "steps must be four step counts >= 1"),
    (["strain", "--fractions", "1.2"], "a fraction must be an area/volume fraction > 0 and < 1"),
    (["strain", "--seed-list", "-1"], "a seed must be a whole number >= 0, got -1"),
    (["system1", "--gtols", "0.1,0"], "--gtols: a checkpoint must be a gradient norm > 0 eV/Å"),
    (["all", "--gtol", "0"], "--gtol must be a gradient norm > 0 eV/Å, got 0.0 eV/Å"),
])
def test_paper_refuses_a_bad_setting_before_any_folder(tmp_path, capsys, no_work, argv,
                                                       message):
    out = tmp_path / "results"
    # option values may follow the shared ones: argparse takes the last
    err = refused(["paper", argv[0], "--out", str(out), *PAPER, *argv[1:]], capsys)
    assert message in err
    assert not out.exists()


def test_the_public_functions_check_their_settings():
    with pytest.raises(TypeError, match="unknown StrainCase setting 'gtl'"):
        Experiment("strain", case={"gtl": 1e-3})
    with pytest.raises(ValueError, match=r"mixture must be \(count, particles per aggregate\)"):
        StrainCase(0.3, mixture=((4, 0),))
    with pytest.raises(ValueError, match="dim must be 2 or 3, got 4"):
        StrainCase(0.3, dim=4)
    with pytest.raises(ValueError, match=r"system1_maxiter must be a whole number of "
                                         r"iterations >= 1, got 0"):
        Experiment("system1", system1_maxiter=0)
    with pytest.raises(ValueError, match="retries must be a whole number >= 0, got 1.5"):
        run_members([], retries=1.5)
    with pytest.raises(TypeError, match="progress must be True, False or a file"):
        run_members([], progress=3)
    from ase_vdwcomposite.protocols.schedule import ramp
    with pytest.raises(ValueError, match="a ramp needs a finite target strain, got inf"):
        ramp(float("inf"), 2)
    with pytest.raises(ValueError, match="segment 'ramp:inf:2'"):
        Protocol.parse("ramp:inf:2")


@pytest.mark.parametrize("extra, message", [
    (["--fraction", "1.5"], "--fraction must be an area/volume fraction > 0 and < 1, got 1.5"),
    (["--fraction", "0.3", "--radius", "0"], "--radius must be a particle radius > 0 Å"),
    (["--fraction", "0.3", "--mixture", "0x5"], "--mixture 0x5: counts and sizes must be >= 1"),
    (["--cell", "1000"], "--cell needs 2 lengths for --dim 2, got 1"),
    (["--cell", "1000,-1"], "--cell must be a cell length > 0 Å, got -1.0 Å"),
    (["--fraction", "0.3", "--seed", "-2"], "--seed must be a whole number >= 0, got -2"),
    (["--fraction", "0.3", "--min-gap", "-1"], "--min-gap must be a gap >= 0 Å, got -1.0 Å"),
    (["--fraction", "0.3", "--max-attempts", "0"], "--max-attempts must be a whole number"),
    (["--fraction", "0.3", "-o", "{tmp}/x.foo"], "ASE cannot write this format"),
    (["--fraction", "0.3", "-o", "{tmp}/sub/x.traj"], "no folder"),
    (["--fraction", "0.3", "--png", "{tmp}/y.zzz"], "not a picture format"),
])
def test_build_refuses_a_bad_option_before_building(tmp_path, capsys, no_work, extra, message):
    extra = [e.format(tmp=tmp_path) for e in extra]
    if "-o" not in extra:
        extra += ["-o", str(tmp_path / "s.traj")]
    assert message in refused(["build", *extra], capsys)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("extra, message", [
    (["--threshold", "0"], "--threshold must be a tunnelling gap > 0 Å, got 0.0 Å"),
    (["--simmons", "-1"], "--simmons must be a barrier > 0 eV, got -1.0 eV"),
    (["--area", "0"], "--area must be a contact area > 0 Å², got 0.0 Å²"),
    (["--radius", "0"], "--radius must be a particle radius > 0 Å, got 0.0 Å"),
    (["--index", "abc"], "--index 'abc': not an ASE index"),
    (["--measure", "foo"], "--measure 'foo': choose one of"),
    (["{tmp}/missing.traj", "--outdir", "{tmp}/csv"], "no trajectory"),
    (["--plot", "{tmp}/nodir/x.png"], "no folder"),
])
def test_analyze_refuses_a_bad_option_before_analysing_any_trajectory(
        tmp_path, capsys, no_work, extra, message):
    from ase import Atoms
    from ase.io import write

    good = tmp_path / "run.traj"
    write(good, Atoms("C", positions=[[0, 0, 0]], cell=[10, 10, 10]))
    extra = [e.format(tmp=tmp_path) for e in extra]
    assert message in refused(["analyze", str(good), *extra], capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.traj"]  # no CSV, no folder


def test_a_failed_step_names_its_step_time_and_strain_and_keeps_the_frames_before_it(
        tmp_path, capsys, monkeypatch):
    out = tmp_path / "run.traj"
    jam_at(monkeypatch, 2, seeds=(3,))
    err = refused(["strain", *BUILD, "-o", str(out)], capsys)
    assert err.startswith("vdwcomposite strain: error: deform: pairs still too close")
    assert f"(at step 2 of 4: t = 2.0 s, strain 0.5; {out} keeps steps 0–1)" in err
    assert readable_frames(out) == 2
    monkeypatch.setattr(runner, "step_frame", REAL_STEP_FRAME)
    assert main(["strain", "-o", str(out), "--resume", "-q"]) == 0
    assert readable_frames(out) == 5
