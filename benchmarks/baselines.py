"""Side-by-side runs of a benchmark against an older commit (``--baseline REF``).

A benchmark that takes ``--baseline REF`` measures the working tree and REF at once:

1. :func:`worktree` checks REF out as a git worktree at ``<root>/<sha>`` (``git worktree add
   --detach``; reused when it is there already, or when another clean worktree of this
   repository has REF checked out);
2. :func:`run_pair` starts the baseline worktree's *own copy* of the script
   (``<worktree>/benchmarks/<script>.py``), with ``PYTHONPATH=<worktree>`` so that it imports
   its own package, and this tree's script beside it, concurrently, one process per core: both
   sides see the same load, and each calls the API of its own commit
   (``same_script=True``: REF's code runs this tree's script instead, through ``VDW_CODE``,
   for a measurement that calls only API both commits share);
3. the caller compares what the two printed — the rows of a ``--json`` file where both sides
   write one (:class:`Side`.json), else the Markdown tables of their output
   (:func:`merged_tables` prints them as one table, cells ``base → new (×ratio)``).

The worktrees live under ``$VDW_BASELINES`` (default ``<tmp>/ase_vdwcomposite-baselines``);
remove one with ``git worktree remove <path>``.  A cold worktree compiles the numba kernels in
its first run (each benchmark warms up outside its timings).

    python benchmarks/bench_equilibrium.py --baseline 7d92777 --same-script
    python benchmarks/bench_newton_variants.py --fractions 0.30 --seeds 1,2 --baseline 7d92777
    python benchmarks/baselines.py 7d92777          # only check REF out, print its path
"""
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def _git(*args, cwd=REPO):
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                          text=True).stdout.strip()


def resolve(ref):
    """The full commit hash of ``ref``."""
    try:
        return _git("rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}")
    except subprocess.CalledProcessError:
        raise SystemExit(f"--baseline {ref}: not a commit of {REPO}") from None


def _clean_worktree_at(sha):
    """A worktree of this repository with ``sha`` checked out and no change to tracked
    files, other than this one, or None."""
    here = str(REPO)
    path = head = None
    for line in _git("worktree", "list", "--porcelain").splitlines() + [""]:
        if line.startswith("worktree "):
            path = line.split(" ", 1)[1]
        elif line.startswith("HEAD "):
            head = line.split(" ", 1)[1]
        elif not line and path:
            if head == sha and os.path.realpath(path) != os.path.realpath(here) and \
                    Path(path, "ase_vdwcomposite").is_dir() and \
                    not _git("status", "--porcelain", "--untracked-files=no", cwd=path):
                return Path(path)
            path = head = None
    return None


def worktree(ref, root=None):
    """A checked-out worktree of ``ref`` (path); created under ``root`` if none is there."""
    sha = resolve(ref)
    root = Path(root or os.environ.get("VDW_BASELINES")
                or Path(tempfile.gettempdir()) / "ase_vdwcomposite-baselines")
    path = root / sha[:12]
    if (path / "ase_vdwcomposite").is_dir() and _git("rev-parse", "HEAD", cwd=path) == sha:
        return path
    other = _clean_worktree_at(sha)
    if other is not None:
        return other
    root.mkdir(parents=True, exist_ok=True)
    _git("worktree", "add", "--detach", str(path), sha)
    return path


@dataclass
class Side:
    """One side of a pair: its label, tree, the process's output and its ``--json`` rows."""
    label: str
    tree: Path
    command: list
    stdout: str = ""
    stderr: str = ""
    returncode: int | None = None
    wall: float = math.nan
    json: object = None
    json_path: Path | None = field(default=None, repr=False)


def has_option(script, option):
    """Whether the script's source defines the command-line option ``option``."""
    return re.search(rf"""["']{re.escape(option)}["']""", Path(script).read_text()) is not None


def _environment(tree):
    env = dict(os.environ, VDW_CODE=str(tree))
    env["PYTHONPATH"] = str(tree) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


def _check_imports(tree):
    """Refuse to run a side that would import another tree's package."""
    out = subprocess.run([sys.executable, "-c", "import ase_vdwcomposite; "
                          "print(ase_vdwcomposite.__file__)"], cwd=tree, env=_environment(tree),
                         capture_output=True, text=True)
    found = Path(out.stdout.strip() or "?").resolve()
    if out.returncode or Path(tree).resolve() not in found.parents:
        raise SystemExit(f"{tree}: imports ase_vdwcomposite from {found}, not its own tree "
                         f"({out.stderr.strip()[-200:]})")


def _warm(sides, code):
    """Run ``code`` in both sides' trees at once (compiles their numba caches, so that the
    timed runs start together and see the same load)."""
    procs = [subprocess.Popen([sys.executable, "-c", code], cwd=Path(s.command[1]).parent,
                              env=_environment(s.tree), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for s in sides]
    for side, proc in zip(sides, procs):
        _, err = proc.communicate()
        if proc.returncode:
            raise SystemExit(f"{side.label}: warm-up failed: {err.strip()[-2000:]}")


def run_pair(script, args, ref, *, base_args=(), new_args=(), json_option="--json",
             same_script=False, warm=None, echo=True):
    """Run ``benchmarks/<script>`` of REF's worktree and of this tree concurrently.

    ``args`` go to both sides, ``base_args`` and ``new_args`` to one (an option only one
    version knows).  A side whose script defines ``json_option`` writes its rows there, read
    back as :attr:`Side.json`.  ``same_script``: the base side runs this tree's script on REF's
    code (``VDW_CODE``), for a measurement that calls only API both commits share.  ``warm``:
    Python code run first in both trees at once (in their ``benchmarks/``), untimed.  Returns
    (base, new); exits if either failed.
    """
    name = Path(script).name
    base_tree = worktree(ref)
    base_script = (HERE if same_script else base_tree / "benchmarks") / name
    if not base_script.exists():
        raise SystemExit(f"--baseline {ref}: it has no benchmarks/{name}")
    sides = [Side(f"base {ref}", base_tree, [sys.executable, str(base_script), *args,
                                              *base_args]),
             Side("new (this tree)", REPO, [sys.executable, str(HERE / name), *args,
                                            *new_args])]
    tmp = Path(tempfile.mkdtemp(prefix="vdw-pair-"))
    for k, side in enumerate(sides):
        _check_imports(side.tree)
        if json_option and has_option(side.command[1], json_option):
            side.json_path = tmp / f"side{k}.json"
            side.command += [json_option, str(side.json_path)]
    if echo:
        for side in sides:
            print(f"- {side.label}: {side.tree} — {' '.join(side.command[1:])}", flush=True)
    if warm:
        _warm(sides, warm)
    procs = []
    for side in sides:
        out = open(tmp / f"{len(procs)}.out", "w+")
        err = open(tmp / f"{len(procs)}.err", "w+")
        procs.append((side, subprocess.Popen(side.command, cwd=side.tree,
                                             env=_environment(side.tree), stdout=out,
                                             stderr=err, text=True),
                      out, err, time.perf_counter()))
    running = list(procs)
    while running:  # each side's wall time to its own end
        for item in list(running):
            side, proc, _, _, t0 = item
            if proc.poll() is not None:
                side.returncode, side.wall = proc.returncode, time.perf_counter() - t0
                running.remove(item)
        time.sleep(0.2)
    for side, proc, out, err, t0 in procs:
        out.seek(0)
        err.seek(0)
        side.stdout, side.stderr = out.read(), err.read()
        out.close()
        err.close()
        if side.json_path is not None and side.json_path.exists():
            side.json = json.loads(side.json_path.read_text())
    failed = [s for s in sides if s.returncode]
    for side in failed:
        print(f"\n{side.label} failed (exit {side.returncode}):\n{side.stderr[-3000:]}",
              file=sys.stderr)
    if failed:
        raise SystemExit(1)
    return tuple(sides)


def without(argv, *options, flags=()):
    """``argv`` without ``options`` (each with its value) and ``flags``."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
            continue
        key = arg.split("=", 1)[0]
        if key in options:
            skip = "=" not in arg
            continue
        if key in flags:
            continue
        out.append(arg)
    return out


def ratio(base, new):
    """new / base as ``×r.rrr``, or ``–``."""
    return f"×{new / base:.3f}" if base and math.isfinite(base) and math.isfinite(new) else "–"


# ---- Markdown tables -------------------------------------------------------------------------

_NUMBER = re.compile(r"^[*>~]*\s*([+\-−]?\d[\d ]*(?:\.\d*)?(?:[eE][+\-−]?\d+)?)")


def _number(cell):
    m = _NUMBER.match(cell.strip())
    if not m:
        return None
    try:
        return float(m.group(1).replace(" ", "").replace("−", "-"))
    except ValueError:
        return None


def tables(text):
    """The Markdown tables of ``text``: a list of (header cells, rows of cells)."""
    out, current = [], None
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("|") and line.endswith("|"):
            cells = [c.strip() for c in line[1:-1].split("|")]
            if current is None:
                current = (cells, [])
                out.append(current)
            elif not all(set(c) <= set("-: ") for c in cells):
                current[1].append(cells)
        else:
            current = None
    return out


def merged_cell(b, n):
    if b == n:
        return b
    x, y = _number(b), _number(n)
    if x is not None and y is not None:
        return f"{b} → {n} ({ratio(x, y)})"
    return f"{b} → {n}"


def _rows(header, rows, columns):
    at = [header.index(c) for c in columns]
    return [[r[k] if k < len(r) else "" for k in at] for r in rows]


def merged_tables(base_text, new_text):
    """Markdown: the tables of both outputs as one, cell by cell (``base → new (×ratio)``;
    equal cells once), over the columns both have (a column one side lacks is named below
    the table).  Tables with another first column or row count are printed one after the
    other."""
    lines = []
    bt, nt = tables(base_text), tables(new_text)
    for k in range(max(len(bt), len(nt))):
        b = bt[k] if k < len(bt) else None
        n = nt[k] if k < len(nt) else None
        lines.append("")
        common = [c for c in n[0] if c in b[0]] if b and n else []
        if common and common[0] == n[0][0] == b[0][0] and len(b[1]) == len(n[1]) and \
                [r[0] for r in b[1]] == [r[0] for r in n[1]]:
            lines.append("| " + " | ".join(common) + " |")
            lines.append("|" + "---|" * len(common))
            for rb, rn in zip(_rows(b[0], b[1], common), _rows(n[0], n[1], common)):
                lines.append("| " + " | ".join(merged_cell(x, y) for x, y in zip(rb, rn))
                             + " |")
            for label, t in (("base", b), ("new", n)):
                only = [c for c in t[0] if c not in common]
                if only:
                    lines.append(f"\n(only {label} has: {', '.join(only)})")
            continue
        for label, t in (("base", b), ("new", n)):
            if t is None:
                continue
            lines.append(f"{label}:\n")
            lines.append("| " + " | ".join(t[0]) + " |")
            lines.append("|" + "---|" * len(t[0]))
            lines.extend("| " + " | ".join(r) + " |" for r in t[1])
            lines.append("")
    return "\n".join(lines)


def compare_outputs(script, argv, ref, *, base_args=(), new_args=(), drop=(), drop_flags=()):
    """The whole of a ``--baseline`` run of a script without rows of its own: both sides with
    ``argv`` (less ``--baseline`` and ``drop``), their tables merged."""
    args = without(argv, "--baseline", *drop, flags=drop_flags)
    base, new = run_pair(script, args, ref, base_args=base_args, new_args=new_args,
                         json_option=None)
    print(f"\nside by side, concurrently (base wall {base.wall:.0f} s, new {new.wall:.0f} s)")
    print(merged_tables(base.stdout, new.stdout))
    return base, new


def cores():
    return os.cpu_count() or 1


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python benchmarks/baselines.py REF")
    print(worktree(sys.argv[1]))
