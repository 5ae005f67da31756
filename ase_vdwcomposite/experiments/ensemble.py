"""Run many independent ensemble members in parallel: local processes or a Dask cluster.

A :class:`Member` is one simulation (e.g. one seed of one parameter set). It is finished iff its
``done`` marker file exists; the marker holds its JSON summary, so a rerun skips it. The marker is
written by the worker, atomically, so members that finished survive an interrupted parent.
"""
import json
import numbers
import os
import socket
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

__all__ = ["Member", "EnsembleReport", "EnsembleError", "run_members", "retryable"]


@dataclass(frozen=True)
class Member:
    """One independent simulation of an ensemble.

    Parameters
    ----------
    key : str
        Unique, human-readable name, e.g. ``"fraction0.30/seed03"``.
    func : callable
        Module-level (picklable) function, called as ``func(**kwargs)``; returns a
        JSON-serialisable dict (the member's summary).
    kwargs : dict
        Picklable keyword arguments of `func`.
    done : Path
        Marker file (made absolute): the member is finished iff it exists. It holds the JSON
        object ``{"key", "result", "wall_time" (s), "host", "pid", "attempt"}``.
    """
    key: str
    func: Callable
    kwargs: dict
    done: Path

    def __post_init__(self):
        if not callable(self.func):
            raise TypeError(f"member {self.key!r}: func must be callable, got {self.func!r}")
        if not isinstance(self.kwargs, dict):
            raise TypeError(f"member {self.key!r}: kwargs must be a dict, got "
                            f"{type(self.kwargs).__name__}")
        object.__setattr__(self, "done", Path(self.done).absolute())


class EnsembleError(RuntimeError):
    """Some members of an ensemble failed; ``report`` is the :class:`EnsembleReport`."""

    def __init__(self, message, report=None):
        super().__init__(message)
        self.report = report


@dataclass
class EnsembleReport:
    """Outcome of :func:`run_members`.

    ``results``: key -> result dict of every finished member (run now or skipped);
    ``ran``, ``skipped``: keys finished in this call, and keys whose marker existed;
    ``failed``: key -> error, message and traceback of members that failed (after their
    retries, if the error was retryable: :func:`retryable`);
    ``failures``: key -> the failure as data: ``error`` (one line, ``Type: message``),
    ``notes`` (the exception's notes), ``type`` (its class name), ``attempts`` (made in this
    call), ``retryable``, ``host``, ``pid``, ``traceback``;
    ``attempts``: key -> attempts made in this call (skipped members are absent);
    ``wall_time``: duration of the call, s. Keys are in member order.
    """
    results: dict = field(default_factory=dict)
    ran: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    attempts: dict = field(default_factory=dict)
    wall_time: float = 0.0
    failures: dict = field(default_factory=dict)

    @property
    def ok(self):
        """True if no member failed."""
        return not self.failed

    def __str__(self):
        n = len(self.results) + len(self.failed)
        text = (f"{n} members in {_clock(self.wall_time)}: {len(self.ran)} ran, "
                f"{len(self.skipped)} skipped, {len(self.failed)} failed")
        return text + (f" ({', '.join(self.failed)})" if self.failed else "")

    def raise_for_failures(self):
        """Raise :class:`EnsembleError` listing every failed key and the first traceback."""
        if self.failed:
            first = next(iter(self.failed))
            raise EnsembleError(f"{len(self.failed)} member(s) failed: {', '.join(self.failed)}\n"
                                f"first failure, {first}: {self.failed[first]}", self)


#: Exceptions a retry can change: the environment failed, not the member's input.  OSError's
#: subclasses that name a missing, existing or forbidden path are the member's own doing.
_ENVIRONMENTAL = (MemoryError, OSError)
_DETERMINISTIC_OS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
                     PermissionError)
#: Failures of the worker process rather than of the member's code, by class name (Dask's
#: KilledWorker need not be importable here).
_WORKER_DEATHS = ("BrokenProcessPool", "KilledWorker")


def retryable(exc):
    """True if a retry of the member that raised ``exc`` can end otherwise: its worker process
    died or was killed (``BrokenProcessPool``, Dask's ``KilledWorker``), memory ran out
    (``MemoryError``) or the environment failed (``OSError`` and its subclasses such as
    ``ConnectionError`` or ``TimeoutError``, but not ``FileNotFoundError``,
    ``FileExistsError``, ``IsADirectoryError``, ``NotADirectoryError``, ``PermissionError``).
    Anything else — ``ValueError``, a jam, a minimiser failure, any ``RuntimeError`` — is a
    deterministic function of the member's input and is not retried."""
    if any(c.__name__ in _WORKER_DEATHS for c in type(exc).__mro__):
        return True
    return isinstance(exc, _ENVIRONMENTAL) and not isinstance(exc, _DETERMINISTIC_OS)


def _execute(member, attempt):
    """Run one member (in the worker) and write its marker; failures are returned, not raised.

    The traceback is formatted here, as a string, so that it survives pickling.
    """
    start = time.perf_counter()
    where = {"host": socket.gethostname(), "pid": os.getpid(), "attempt": attempt}
    try:
        result = member.func(**member.kwargs)
        if not isinstance(result, dict):
            raise TypeError(f"{getattr(member.func, '__qualname__', member.func)} returned "
                            f"{type(result).__name__}, not a dict")
        text = json.dumps({"key": member.key, "result": result,
                           "wall_time": time.perf_counter() - start, **where}, indent=1)
        member.done.parent.mkdir(parents=True, exist_ok=True)
        tmp = member.done.with_suffix(member.done.suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, member.done)
    except Exception as exc:
        return {"ok": False, "key": member.key, "error": _one_line(exc), "notes": _notes(exc),
                "type": type(exc).__name__, "retryable": retryable(exc),
                "traceback": traceback.format_exc(), **where}
    return {"ok": True, **json.loads(text)}   # the JSON round trip: same as a later skip loads


class _Book:
    """Bookkeeping shared by the backends: the queue, attempts, retries, the progress bar."""

    def __init__(self, todo, retries, bar):
        self.queue, self.retries, self.bar = deque(todo), retries, bar
        self.attempts = {m.key: 0 for m in todo}
        self.results, self.failed, self.failures, self.suspects = {}, {}, {}, set()

    def settle(self, member, record):
        """Book one charged attempt (a worker record or an exception); True to resubmit (a
        :func:`retryable` failure with retries left)."""
        self.attempts[member.key] += 1
        if isinstance(record, BaseException):
            tb = "".join(traceback.format_exception(record))
            record = {"ok": False, "error": _one_line(record), "notes": _notes(record),
                      "type": type(record).__name__, "retryable": retryable(record),
                      "traceback": tb,
                      "attempt": self.attempts[member.key], "host": "?", "pid": "?"}
        n = self.attempts[member.key]
        if record["ok"]:
            self.results[member.key] = record["result"]
        elif record.get("retryable", True) and n <= self.retries:
            return True
        else:
            if n > 1:
                tried = f"failed {n} attempts"
            elif not record.get("retryable", True):
                tried = "not retried: a deterministic error"
            else:
                tried = "not retried: no retries left"
            notes = record.get("notes", [])
            self.failed[member.key] = (f"{record['error']}{''.join(f' ({t})' for t in notes)} "
                                       f"({tried}; host {record['host']}, pid {record['pid']})"
                                       f"\n{record['traceback']}")
            self.failures[member.key] = dict(
                error=record["error"], notes=notes, type=record.get("type", "?"), attempts=n,
                retryable=bool(record.get("retryable", True)), host=record["host"],
                pid=record["pid"], traceback=record["traceback"])
        self.bar.update(ran=1, failed=not record["ok"])
        return False


def _run_serial(book):
    while book.queue:
        m = book.queue.popleft()
        if book.settle(m, _execute(m, book.attempts[m.key] + 1)):
            book.queue.append(m)


def _start_pool(nworkers):
    """A spawn-context pool with every worker started: CPython 3.11 spawns workers on demand and
    can leave one off the list it watches, so a death went unnoticed until another result came."""
    # one member per core: a member's numba threads (the all-pairs resistances of large
    # networks) would oversubscribe them, so workers get one unless the user chose otherwise
    unset = "NUMBA_NUM_THREADS" not in os.environ
    if unset:
        os.environ["NUMBA_NUM_THREADS"] = "1"  # read by the spawned workers as they start
    try:
        pool = ProcessPoolExecutor(nworkers, mp_context=get_context("spawn"))
        ready = [pool.submit(os.getpid) for _ in range(nworkers)]
        wait(ready)
    finally:
        if unset:
            del os.environ["NUMBA_NUM_THREADS"]
    if any(f.exception() for f in ready):
        pool.shutdown()
        raise RuntimeError("the worker processes failed to start; a script that runs members "
                           "must guard its entry point with `if __name__ == \"__main__\":`"
                           ) from next(f.exception() for f in ready if f.exception())
    return pool


def _warm(pool, warmup, bar):
    """Run the ``warmup`` callables once each on the pool, in parallel, and wait for them.  A
    warm-up only saves time (e.g. compiles kernels into the cache the members then load), so
    its failure is left for the members to meet."""
    bar.draw(WARMUP_TEXT)
    wait([pool.submit(w) for w in warmup])
    bar.warmed()


#: What the bar shows while the warm-ups run.
WARMUP_TEXT = "compiling the numba kernels (cached: only the first run after an install)"


def _run_local(book, nworkers, warmup=()):
    """Process pool. After a worker death, the members then in flight (the culprit is not known)
    are rerun one at a time, uncharged; a death while a member runs alone counts as its failure."""
    pool, inflight, finished = None, {}, False
    try:
        while book.queue or inflight:
            if pool is None:
                pool = _start_pool(nworkers)
                if warmup:
                    _warm(pool, warmup, book.bar)
                    warmup = ()
            try:
                while book.queue and len(inflight) < nworkers:
                    m = book.queue[0]
                    if m.key in book.suspects and inflight:
                        break
                    inflight[pool.submit(_execute, m, book.attempts[m.key] + 1)] = m
                    book.queue.popleft()
                    if m.key in book.suspects:
                        break
            except BrokenProcessPool:      # a worker died (idle, or since the last wait)
                if not inflight:
                    pool.shutdown()
                    pool = None
                    continue
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                done = set(inflight)
                wait(done)        # a broken pool fails every future still in flight at once
            died = [f for f in done if isinstance(f.exception(), BrokenProcessPool)]
            for f in done:
                m = inflight.pop(f)
                if f in died and len(died) > 1:
                    book.suspects.add(m.key)
                    book.queue.appendleft(m)
                elif book.settle(m, f.exception() or f.result()):
                    book.queue.append(m)
            if died:
                pool.shutdown()
                pool = None
        finished = True
    finally:       # on an interrupt: cancel what has not started, do not wait for the rest
        if pool is not None:
            pool.shutdown(wait=finished, cancel_futures=True)


def _run_dask(book, scheduler):
    try:
        import distributed
    except ImportError as exc:
        raise ImportError('running members on a Dask cluster needs distributed: '
                          'pip install "dask[distributed]"') from exc
    own = not isinstance(scheduler, distributed.Client)
    client = distributed.Client(scheduler) if own else scheduler
    futures = {}

    def submit(m):
        f = client.submit(_execute, m, book.attempts[m.key] + 1, pure=False)
        futures[f] = m
        return f

    try:
        pending = distributed.as_completed([submit(m) for m in book.queue])
        book.queue.clear()
        for f in pending:
            m = futures.pop(f)
            try:
                record = f.result()
            except Exception as exc:           # e.g. KilledWorker, unpicklable member
                record = exc
            if book.settle(m, record):
                pending.add(submit(m))
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        if own:
            client.close()


def run_members(members, *, scheduler=None, workers=None, retries=1, progress=True,
                warmup=()):
    """Run ensemble members in parallel, skipping those whose ``done`` marker exists.

    Parameters
    ----------
    members : iterable of Member
        Keys and done paths must be unique.
    scheduler : None, str, distributed.Client or cluster, optional
        None: local processes ("spawn" context). A ``"tcp://host:port"`` address or a cluster
        object: a Dask client is created and closed afterwards. A ``distributed.Client`` is used
        as is and left open.
    workers : int, optional
        Local processes, default ``os.cpu_count()``, capped at the number of members to run.
        ``workers=1`` runs the members serially in this process (no pool; handy for debugging,
        but a member that kills its process kills the caller).
    retries : int
        A member whose failure a retry can change is resubmitted up to `retries` more times:
        its worker process died or was killed, memory ran out, or the environment failed
        (``OSError`` such as a lost connection; :func:`retryable` has the rule).  A
        deterministic error (``ValueError``, a jammed deformation, a minimiser failure, any
        other exception of the member's code) fails the member at once: a retry would repeat
        it.
    progress : bool or file
        True: progress bar on stderr, False: silent, or a file object to write it to.
    warmup : sequence of callables, optional
        Picklable zero-argument functions run once each, in parallel, on a local pool before
        the members, e.g. to compile numba kernels once, split across the workers, instead of
        every worker compiling all of them.  Not run serially or on Dask.

    Returns
    -------
    EnsembleReport
        Failures are reported, not raised: call ``report.raise_for_failures()``.

    Notes
    -----
    On KeyboardInterrupt pending members are cancelled and the exception re-raised; members that
    finished keep their markers. Local members already running are not killed: they finish (and
    write their markers) unless the interrupt reached them too, as a terminal's Ctrl-C does.
    On a cluster the markers must be on a filesystem that the workers and the caller share.
    """
    start = time.perf_counter()
    members = list(members)
    keys, paths = {}, {}
    for m in members:
        if not isinstance(m, Member):
            raise TypeError(f"expected Member, got {type(m).__name__}")
        if m.key in keys:
            raise ValueError(f"duplicate member key {m.key!r}")
        path = m.done.resolve()
        if path in paths:
            raise ValueError(f"members {paths[path]!r} and {m.key!r} share the done marker "
                             f"{m.done}")
        keys[m.key], paths[path] = m, m.key
    check_execution(retries=retries, workers=workers, scheduler=scheduler, progress=progress,
                    warmup=warmup)
    skipped = {}
    for m in members:
        if m.done.exists():
            try:
                skipped[m.key] = json.loads(m.done.read_text())["result"]
            except (ValueError, KeyError) as exc:
                raise ValueError(f"member {m.key!r}: done marker {m.done} is unreadable ({exc}); "
                                 "delete it to rerun the member") from exc
    todo = [m for m in members if m.key not in skipped]
    stream = sys.stderr if progress is True else (progress or None)
    book = _Book(todo, retries, _Bar(stream, len(members), len(skipped), start))
    try:
        if todo and scheduler is not None:
            _run_dask(book, scheduler)
        elif todo and workers == 1:
            _run_serial(book)
        elif todo:
            _run_local(book, min(workers or os.cpu_count() or 1, len(todo)), warmup)
    except KeyboardInterrupt:
        book.bar.draw("interrupted: " + book.bar.line(), end="\n")
        raise
    found = {**skipped, **book.results}
    report = EnsembleReport(results={k: found[k] for k in keys if k in found},
                            ran=[k for k in keys if k in book.results], skipped=list(skipped),
                            failed={k: book.failed[k] for k in keys if k in book.failed},
                            attempts={k: book.attempts[k] for k in keys if k in book.attempts},
                            wall_time=time.perf_counter() - start,
                            failures={k: book.failures[k] for k in keys if k in book.failures})
    book.bar.close(report)
    return report


def check_execution(*, retries=1, workers=None, scheduler=None, progress=True, warmup=()):
    """Raise ValueError or TypeError, naming the parameter and its value, unless these are
    valid :func:`run_members` settings: ``retries`` a whole number >= 0, ``workers`` None or a
    whole number >= 1, ``scheduler`` None, an address string or a Dask client/cluster,
    ``progress`` a bool or a writable file, ``warmup`` callables."""
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ValueError(f"retries must be a whole number >= 0, got {_plain(retries)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise ValueError(f"workers must be a whole number >= 1 (processes), got "
                         f"{_plain(workers)}")
    if isinstance(scheduler, str) and not scheduler.strip():
        raise ValueError("scheduler must be a Dask scheduler address such as "
                         "tcp://host:port, got an empty string")
    if scheduler is not None and not isinstance(scheduler, str) and \
            not hasattr(scheduler, "scheduler_address") and not hasattr(scheduler, "submit"):
        raise TypeError(f"scheduler must be None, an address (tcp://host:port), a Dask client "
                        f"or a cluster, got {type(scheduler).__name__}")
    if not isinstance(progress, bool) and not hasattr(progress, "write") and \
            progress is not None:
        raise TypeError(f"progress must be True, False or a file, got "
                        f"{type(progress).__name__}")
    for w in warmup:
        if not callable(w):
            raise TypeError(f"warmup must hold callables, got {w!r}")


def _plain(x):
    """A value as an error message shows it: numbers plain (0.0, not np.float64(0.0))."""
    if isinstance(x, numbers.Integral) and not isinstance(x, bool):
        return str(int(x))
    if isinstance(x, numbers.Real):
        return repr(float(x))
    return repr(x)


def _one_line(exc):
    """``Type: first line of the message``."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _notes(exc):
    """The notes added to ``exc`` (e.g. where a strain run failed), as strings."""
    return [str(n) for n in getattr(exc, "__notes__", [])]


def _clock(seconds):
    """'1m03s' style duration."""
    m, s = divmod(round(seconds), 60)
    return f"{m // 60}h{m % 60:02d}m{s:02d}s" if m >= 60 else f"{m}m{s:02d}s"


class _Bar:
    """Single-line text progress bar: redrawn with '\\r' on a TTY, else one line per member."""

    def __init__(self, stream, total, skipped, start, width=20):
        self.stream, self.total, self.width, self.start = stream, total, width, start
        self.since = start  # the ETA's clock: starts after the warm-ups
        self.skipped, self.ran, self.failed = skipped, 0, 0
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.draw()

    def line(self):
        n, elapsed = self.skipped + self.ran, time.perf_counter() - self.start
        fill = self.width * n // max(self.total, 1)
        rate = (time.perf_counter() - self.since) / self.ran if self.ran else None
        eta = _clock(rate * (self.total - n)) if self.ran else "?"
        return (f"[{'#' * fill}{'.' * (self.width - fill)}] {n}/{self.total} members  "
                f"{self.skipped} skipped  {self.failed} failed  elapsed {_clock(elapsed)}  "
                f"eta {eta}")

    def draw(self, text=None, end=""):
        if self.stream is not None:
            text = text or self.line()
            self.stream.write(f"\r{text:<100}{end}" if self.tty else text + "\n")
            self.stream.flush()

    def warmed(self):
        self.since = time.perf_counter()
        self.draw()

    def update(self, ran, failed):
        self.ran, self.failed = self.ran + ran, self.failed + failed
        self.draw()

    def close(self, report):
        if self.tty:
            self.draw(end="\n")
        self.draw(f"done: {report}", end="\n")
