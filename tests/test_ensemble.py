"""run_members: local processes, in-process serial, Dask; skips, retries, worker deaths, progress."""
import io
import json
import os
import signal

import pytest

from ase_vdwcomposite.experiments import EnsembleError, Member, run_members
from functools import partial

from ase_vdwcomposite.experiments._demo import (
    always_fail,
    die,
    exists,
    fail_until,
    numba_threads,
    seeded,
    square,
    touch,
)

MARKER_KEYS = {"key", "result", "wall_time", "host", "pid", "attempt"}


@pytest.fixture(autouse=True)
def deadline():
    """A hang (e.g. a lost worker death) fails the test instead of blocking the suite."""
    def expire(signum, frame):
        raise TimeoutError("test took longer than 60 s")
    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def squares(tmp_path, n=4):
    return [Member(f"x{x}", square, {"x": x}, tmp_path / f"x{x}" / "done.json") for x in range(n)]


def test_local_processes(tmp_path):
    members = squares(tmp_path)
    report = run_members(members, workers=2, progress=False)
    assert report.ok and report.skipped == [] and report.failed == {}
    assert report.ran == ["x0", "x1", "x2", "x3"]
    assert report.results == {f"x{x}": {"x": x, "square": x * x} for x in range(4)}
    assert report.attempts == {f"x{x}": 1 for x in range(4)}
    for m in members:
        marker = json.loads(m.done.read_text())
        assert set(marker) == MARKER_KEYS
        assert marker["key"] == m.key and marker["attempt"] == 1 and marker["wall_time"] >= 0
        assert marker["result"] == report.results[m.key]
        assert marker["pid"] != os.getpid()          # ran in a worker process
        assert not m.done.with_suffix(".json.tmp").exists()


def test_local_workers_run_numba_on_one_thread_each(tmp_path, monkeypatch):
    # one member per core: numba threads inside a member would oversubscribe the cores
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    members = [Member(f"t{k}", numba_threads, {}, tmp_path / f"t{k}.json") for k in range(2)]
    report = run_members(members, workers=2, progress=False)
    assert report.results == {"t0": {"numba_threads": 1}, "t1": {"numba_threads": 1}}
    assert "NUMBA_NUM_THREADS" not in os.environ  # the parent's own setting is left alone
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")  # a user's choice is kept
    members = [Member(f"u{k}", numba_threads, {}, tmp_path / f"u{k}.json") for k in range(2)]
    assert run_members(members, workers=2, progress=False).results["u0"] == {"numba_threads": 2}


def test_warmups_run_once_each_in_parallel_before_the_members(tmp_path):
    marks = [tmp_path / "warm0", tmp_path / "warm1"]
    members = [Member(f"m{k}", exists, {"path": str(marks[k % 2])}, tmp_path / f"m{k}.json")
               for k in range(4)]
    out = io.StringIO()
    report = run_members(members, workers=2, progress=out,
                         warmup=[partial(touch, str(p)) for p in marks])
    assert report.ok and all(r["exists"] for r in report.results.values())
    warm_pids = {int(p.read_text()) for p in marks}
    assert len(warm_pids) == 2 and os.getpid() not in warm_pids  # in parallel, in the pool
    assert {r["pid"] for r in report.results.values()} <= warm_pids  # the same workers
    assert "compiling" in out.getvalue()
    # serially there is no pool to warm: the warm-ups are not run
    for m in members:
        m.done.unlink()
    for p in marks:
        p.unlink()
    run_members(members, workers=1, progress=False,
                warmup=[partial(touch, str(p)) for p in marks])
    assert not any(p.exists() for p in marks)


def test_rerun_skips(tmp_path):
    first = run_members(squares(tmp_path), workers=1, progress=False)
    assert first.ran == ["x0", "x1", "x2", "x3"]
    assert {json.loads(m.done.read_text())["pid"] for m in squares(tmp_path)} == {os.getpid()}
    # same markers, a function that would fail if called: nothing may run
    again = [Member(m.key, always_fail, {}, m.done) for m in squares(tmp_path)]
    second = run_members(again, progress=False)
    assert second.ran == [] and second.attempts == {} and second.ok
    assert second.skipped == ["x0", "x1", "x2", "x3"]
    assert second.results == first.results


def test_retry_and_failures(tmp_path):
    members = squares(tmp_path, 2) + [
        Member("flaky", fail_until, {"path": str(tmp_path / "calls"), "n": 1}, tmp_path / "flaky.json"),
        Member("bad", always_fail, {}, tmp_path / "bad.json")]
    report = run_members(members, workers=2, retries=1, progress=False)
    # the environmental failure (ConnectionError) is retried, the deterministic one is not
    assert report.attempts == {"x0": 1, "x1": 1, "flaky": 2, "bad": 1}
    assert report.results["flaky"] == {"calls": 2}
    assert json.loads((tmp_path / "flaky.json").read_text())["attempt"] == 2
    assert report.ran == ["x0", "x1", "flaky"] and list(report.failed) == ["bad"]
    assert "ValueError: always fails" in report.failed["bad"]
    assert "Traceback" in report.failed["bad"] and "in always_fail" in report.failed["bad"]
    assert "not retried: a deterministic error" in report.failed["bad"]
    assert report.failures["bad"]["attempts"] == 1 and not report.failures["bad"]["retryable"]
    assert report.failures["bad"]["error"] == "ValueError: always fails"
    assert not (tmp_path / "bad.json").exists() and not report.ok
    assert "bad" in str(report)
    with pytest.raises(EnsembleError, match="bad") as info:
        report.raise_for_failures()
    assert "always fails" in str(info.value) and info.value.report is report


def test_no_retries_serial(tmp_path):
    member = Member("flaky", fail_until, {"path": str(tmp_path / "calls"), "n": 1}, tmp_path / "f.json")
    report = run_members([member], workers=1, retries=0, progress=False)
    assert list(report.failed) == ["flaky"] and report.attempts == {"flaky": 1}
    assert "planned failure 1 of 1" in report.failed["flaky"]


@pytest.mark.slow
def test_dying_worker(tmp_path):
    # "dead" kills its worker, which breaks the pool, once "slow" has started its 1 s sleep
    calls = tmp_path / "calls"
    slow = Member("slow", fail_until, {"path": str(calls), "n": 0, "delay": 1.0}, tmp_path / "s.json")
    dead = Member("dead", die, {"wait_for": calls}, tmp_path / "dead.json")
    report = run_members([slow, dead] + squares(tmp_path, 1), workers=2, retries=0, progress=False)
    assert list(report.failed) == ["dead"] and "BrokenProcessPool" in report.failed["dead"]
    assert report.ran == ["slow", "x0"] and report.attempts["dead"] == 1
    # the bystander ran twice (killed with the pool, then alone) without being charged
    assert report.results["slow"] == {"calls": 2} and report.attempts["slow"] == 1
    assert not (tmp_path / "dead.json").exists()


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster


def seeds(directory):
    return [Member(f"seed{s:02d}", seeded, {"seed": s}, directory / f"seed{s:02d}.json")
            for s in range(4)]


def test_dask_matches_local(tmp_path, cluster):
    local = run_members(seeds(tmp_path / "local"), workers=2, progress=False)
    flaky = Member("flaky", fail_until, {"path": str(tmp_path / "calls"), "n": 1}, tmp_path / "f.json")
    dask = run_members(seeds(tmp_path / "dask") + [flaky], scheduler=cluster.scheduler_address,
                       retries=1, progress=False)
    assert dask.ok and dask.attempts["flaky"] == 2 and dask.results.pop("flaky") == {"calls": 2}
    assert json.dumps(dask.results) == json.dumps(local.results)
    for a, b in zip(seeds(tmp_path / "local"), seeds(tmp_path / "dask")):
        assert json.loads(a.done.read_text())["result"] == json.loads(b.done.read_text())["result"]
    serial = run_members(seeds(tmp_path / "serial"), workers=1, progress=False)
    assert json.dumps(serial.results) == json.dumps(local.results)


def test_dask_client_failure_stays_open(tmp_path, cluster):
    distributed = pytest.importorskip("distributed")
    with distributed.Client(cluster) as client:
        members = [Member("bad", always_fail, {}, tmp_path / "bad.json")] + seeds(tmp_path)[:1]
        report = run_members(members, scheduler=client, retries=0, progress=False)
        assert client.status == "running"           # a client passed in is not closed
        assert list(report.failed) == ["bad"] and "always fails" in report.failed["bad"]
        assert report.ran == ["seed00"]


def test_dask_dying_worker(tmp_path, cluster):
    # Dask retries the task on fresh workers, then gives up with KilledWorker: a failure, no hang
    members = [Member("dead", die, {}, tmp_path / "dead.json")] + squares(tmp_path, 1)
    report = run_members(members, scheduler=cluster.scheduler_address, retries=0, progress=False)
    assert list(report.failed) == ["dead"] and "KilledWorker" in report.failed["dead"]
    assert report.results == {"x0": {"x": 0, "square": 0}}


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="'x1'"):
        run_members(squares(tmp_path) + squares(tmp_path)[1:2], progress=False)
    twin = Member("twin", square, {"x": 0}, tmp_path / "x0" / "done.json")
    with pytest.raises(ValueError, match="'x0' and 'twin'"):
        run_members(squares(tmp_path) + [twin], progress=False)
    with pytest.raises(TypeError, match="notfunc"):
        run_members([Member("notfunc", 42, {}, tmp_path / "n.json")], progress=False)
    assert not any(tmp_path.iterdir())               # nothing ran


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress(tmp_path):
    log = io.StringIO()
    run_members(squares(tmp_path)[:1], workers=1, progress=False)
    run_members(squares(tmp_path), workers=1, progress=log)
    lines = log.getvalue().splitlines()
    assert lines[0].startswith("[#####....") and "1/4 members  1 skipped  0 failed" in lines[0]
    assert "4/4 members" in log.getvalue() and len(lines) == 5    # start, one per member, final
    assert lines[-1].startswith("done: 4 members") and "\r" not in log.getvalue()
    tty = Tty()
    run_members(squares(tmp_path / "tty", 2), workers=1, progress=tty)
    assert tty.getvalue().count("\r") == 5 and "2/2 members" in tty.getvalue()


class InterruptAfterFirst(io.StringIO):
    """Progress stream that raises KeyboardInterrupt once the first member has finished."""

    def write(self, text):
        if "1/4 members" in text and not getattr(self, "fired", False):
            self.fired = True
            raise KeyboardInterrupt
        return super().write(text)


@pytest.mark.parametrize("workers", [1, 2])
def test_keyboard_interrupt_keeps_finished(tmp_path, workers):
    members = squares(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        run_members(members, workers=workers, progress=InterruptAfterFirst())
    assert sum(m.done.exists() for m in members) >= 1
    if workers == 1:
        assert [m.done.exists() for m in members] == [True, False, False, False]
