"""The README stays true: CI runs its test command verbatim, its main command writes what it
names and reports a number in every cell of the phenomena table, and its Python examples run
as pasted, in order."""
import math
import re
from pathlib import Path

import pytest

from ase_vdwcomposite.testing import find_row, table_rows

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DENSITIES = ("0.22", "0.26", "0.30", "0.38")  # the main job's area fractions, 2 seeds each


def fenced_blocks(text, language):
    """The bodies of the ```language blocks of ``text``, in order."""
    blocks, inside = [], False
    for line in text.splitlines():
        if line.strip() == "```" + language:
            inside, block = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append("\n".join(block))
        elif inside:
            block.append(line)
    return blocks


def sh_blocks(text):
    return fenced_blocks(text, "sh")


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def leading_number(cell):
    """The number a phenomena cell starts with ("3.51 (×10^±0.062), a rise": 3.51), or None."""
    m = _NUMBER.match(cell.replace("−", "-"))
    return float(m.group()) if m else None


def test_leading_number_reads_the_cells_of_a_report():
    assert leading_number("3.51 (×10^±0.062), a rise") == 3.51
    assert leading_number("-0.0355 ± 0.084") == -0.0355
    assert leading_number("0.953 ± 0.015 s") == 0.953
    assert leading_number("— (τ beyond the 12 s hold: not resolved; fitted 9.58e+03 s)") is None


def test_ci_runs_the_readme_test_command():
    main, tests = sh_blocks((ROOT / "README.md").read_text())[:2]
    assert "pytest" in tests and "vdwcomposite paper" in main
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests in ci


@pytest.mark.slow
def test_main_command_runs_and_writes_the_figure_and_report_it_names(tmp_path):
    """The README's first command, after the install: its vdwcomposite arguments, run as is.
    Its report has a row of numbers for every density, and its trajectories are plain ASE."""
    import subprocess
    import sys

    import ase.io
    main = sh_blocks(README.read_text())[0]
    words = main.split()
    args = words[next(k for k, w in enumerate(words) if w.endswith("vdwcomposite")) + 1:]
    out = subprocess.run([sys.executable, "-m", "ase_vdwcomposite.cli", *args],
                         capture_output=True, text=True, cwd=tmp_path, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    readme = README.read_text()
    for name in ("paper-results/strain/strain.png", "paper-results/strain/report.md"):
        assert name in readme and (tmp_path / name).is_file(), name
    report = (tmp_path / "paper-results/strain/report.md").read_text()
    header = next(r for r in table_rows(report) if r[0] == "area fraction")
    assert header[1] == "seeds" and len(header) >= 8, header
    for fraction in DENSITIES:
        row = find_row(report, fraction, "2")  # every density, 2 seeds each
        assert row is not None, fraction
        for name, cell in zip(header[2:], row[2:]):
            value = leading_number(cell)
            if value is None:  # only a time constant may be flagged instead of printed
                assert "τ" in name and cell.startswith("— ("), (fraction, name, cell)
            else:
                assert math.isfinite(value), (fraction, name, cell)
        rise = leading_number(row[header.index(next(h for h in header if "ramp end" in h))])
        assert rise > 0, row
    trajectories = sorted((tmp_path / "paper-results/runs").glob("*/seed*.traj"))
    assert len(trajectories) == 2 * len(DENSITIES), trajectories
    for path in trajectories:
        frames = ase.io.read(path, ":")  # plain ASE, no package reader
        assert len(frames) == 1 + 4 + 12 + 4 + 12, path
        for atoms in frames:
            assert atoms.get_positions().shape == (len(atoms), 3)
            assert len(set(atoms.get_tags())) > 1
            assert atoms.info["radius"] > 0 and "strain" in atoms.info and "time" in atoms.info
        assert frames[-1].info["time"] == pytest.approx(32.0)


@pytest.mark.slow
def test_python_examples_run_as_pasted_in_order(tmp_path, monkeypatch):
    """Every ```python block of the README, in order, in one namespace, in an empty folder."""
    blocks = fenced_blocks(README.read_text(), "python")
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__readme__"}
    for k, block in enumerate(blocks):
        exec(compile(block, f"README.md python block {k + 1}", "exec"), namespace)
    assert namespace["result"].converged
    fresh = namespace["fresh"]
    assert fresh.get_potential_energy() < namespace["frames"][-1].get_potential_energy()
    assert len(namespace["frames"]) > 2  # the ASE optimiser took real steps


@pytest.mark.slow
def test_system1_example_runs_and_writes_its_figure(tmp_path):
    import subprocess
    import sys
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "system1.py"),
                          "--out", str(tmp_path / "s.png"), "--traj", str(tmp_path / "s.traj")],
                         capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert out.returncode == 0, out.stderr
    assert "converged" in out.stdout
    assert (tmp_path / "s.png").stat().st_size > 10000
    from ase.io import read
    assert len(read(tmp_path / "s.traj", index=":")) == 2


def test_the_code_cites_sections_of_docs_model_that_exist():
    """Decisions are cited as `docs/model.md §n`, a file in the repository (not notes outside
    it), and every cited section is there."""
    import re
    heads = set(re.findall(r"^## (\d+)\.", (ROOT / "docs" / "model.md").read_text(), re.M))
    cited = {}
    for path in [*ROOT.glob("ase_vdwcomposite/**/*.py"), *ROOT.glob("tests/*.py"),
                 *ROOT.glob("docs/*.md")]:
        text = path.read_text()
        if path != Path(__file__).resolve():
            assert "DESIGN" + "-NOTES" not in text, path
        for n in re.findall(r"model\.md[\]\)]* §(\d+)", text):
            cited.setdefault(n, path)
    assert cited and set(cited) <= heads, {n: str(p) for n, p in cited.items() if n not in heads}


def test_every_markdown_table_in_the_docs_has_one_width():
    """A cell with an unescaped | (Σ|σ_b|) splits its row: every table of README and docs has
    as many cells in each row as in its header."""
    from ase_vdwcomposite.testing.markdown import table_rows
    checked = 0
    for path in [ROOT / "README.md", *ROOT.glob("docs/**/*.md")]:
        block = []
        for line in [*path.read_text(encoding="utf-8").splitlines(), ""]:
            if line.strip().startswith("|"):
                block.append(line)
                continue
            if block:
                widths = [len(r) for r in table_rows("\n".join(block))]
                assert len(set(widths)) == 1, (str(path), block[0][:80], widths)
                checked += 1
            block = []
    assert checked > 10
