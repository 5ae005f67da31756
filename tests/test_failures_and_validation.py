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
from ase_vdwcomposite.protocols.strain import Protocol, readable_frames, run_strain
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
    assert row["error"].startswith("JammedError: deform: pairs still too close (planned)")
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
