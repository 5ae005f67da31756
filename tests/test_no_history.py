"""The code and its documentation say what the package is, not how it got there: no marker of
the development's history (a numbered stop or issue, a session, a clone of an older commit,
"before … now", "it was …") in the package, docs, tests, benchmarks, examples or README.
The history of the package is CHANGELOG.md's, which is the one file left out."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLACES = ("ase_vdwcomposite", "docs", "tests", "benchmarks", "examples")
SUFFIXES = {".py", ".md", ".ini", ".txt", ".cfg", ".toml", ".sh"}

# Each pattern names a way a line tells history.  Words such as "stop" (a verb, "nonstop",
# --stop-after), "issue" (a problem) and "now" (the present state) are fine on their own.
PATTERNS = {
    "a numbered stop": r"\bstops? ?-?\d+",                   # "stop 22", "stop 21's", "stop22"
    "a numbered issue": r"\bissues? ?#?\d+",                 # "issue 15"
    "a session": r"\bsessions?\b",
    "until stop": r"\buntil stop\b",
    "a clone of an older state": r"\bclone of\b",
    "until then": r"\buntil then\b",
    "before … now": r"\bbefore\b(?:(?!\n\s*\n)[^.]|\.\d){0,100}?\bnow\b",
    "(before: …), before, N": r"\(before: |\bbefore, [~≈]?\d",
    "it was …": r"[(;] ?it was\b",
    "an earlier version":
        r"\b(?:earlier|older|previous|old) (?:versions?|rules?|code|minimiser)\b",
}


def files():
    for place in PLACES:
        for path in sorted((ROOT / place).rglob("*")):
            if path.suffix in SUFFIXES and path.is_file() and "__pycache__" not in path.parts:
                yield path
    yield ROOT / "README.md"


def history_hits(text):
    """(pattern name, line number, matched text) of every history marker in ``text``."""
    hits = []
    for name, pattern in PATTERNS.items():
        for m in re.finditer(pattern, text, re.IGNORECASE):
            line = text.count("\n", 0, m.start()) + 1
            hits.append((name, line, " ".join(m.group().split())[:60]))
    return hits


def test_the_patterns_find_history_and_leave_ordinary_words_alone():
    for told in ("measured in stop 22", "Stop 29: the budget", "the stop22 variant",
                 "as in issue 15", "this session's run", "a clone of its last commit",
                 "before the landing steps: 554 iterations; now 400",
                 "(before: 3.7×)", "before, ~0.2 s of numpy indexing",
                 "(`SUBPROBLEM_RTOL`; it was 0.1 %)",
                 "the old minimiser", "until then it cut the whole step"):
        assert history_hits(told), told
    for ordinary in ("the run stops with an error naming the step", "--stop-after 5",
                     "nonstop", "FIRE on the atoms stops at step 0", "stop_after=None",
                     "checked before any work", "_pair_gaps(before, close, contact)",
                     "an issue with the cell",
                     "the previous step's minimum", "from now on", "run now or skipped",
                     "an older commit in a git worktree (--baseline REF)"):
        assert not history_hits(ordinary), ordinary


def test_no_file_tells_the_history_of_its_development():
    this = Path(__file__).resolve()
    found = {}
    for path in files():
        if path.resolve() == this:
            continue
        hits = history_hits(path.read_text(encoding="utf-8", errors="replace"))
        if hits:
            found[str(path.relative_to(ROOT))] = hits
    summary = {p: f"{len(h)}: " + "; ".join(f"line {n} {t!r}" for _, n, t in h[:3])
               for p, h in found.items()}
    assert not found, f"{sum(len(h) for h in found.values())} history markers: {summary}"
