"""The README's two commands stay true: CI runs the test command verbatim."""
from pathlib import Path

import pytest

from ase_vdwcomposite.testing import find_row

ROOT = Path(__file__).resolve().parent.parent


def sh_blocks(text):
    blocks, inside = [], False
    for line in text.splitlines():
        if line.strip() == "```sh":
            inside, block = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append("\n".join(block))
        elif inside:
            block.append(line)
    return blocks


def test_ci_runs_the_readme_test_command():
    main, tests = sh_blocks((ROOT / "README.md").read_text())[:2]
    assert "pytest" in tests and "vdwcomposite paper" in main
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests in ci


@pytest.mark.slow
def test_main_command_runs_and_writes_the_figure_and_report_it_names(tmp_path):
    """The README's first command, after the install: its vdwcomposite arguments, run as is."""
    import subprocess
    import sys
    main = sh_blocks((ROOT / "README.md").read_text())[0]
    words = main.split()
    args = words[next(k for k, w in enumerate(words) if w.endswith("vdwcomposite")) + 1:]
    out = subprocess.run([sys.executable, "-m", "ase_vdwcomposite.cli", *args],
                         capture_output=True, text=True, cwd=tmp_path, timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    readme = (ROOT / "README.md").read_text()
    for name in ("paper-results/strain/strain.png", "paper-results/strain/report.md"):
        assert name in readme
        assert (tmp_path / name).stat().st_size > 1000
    report = (tmp_path / "paper-results/strain/report.md").read_text()
    for fraction in ("0.22", "0.26", "0.30", "0.38"):
        assert find_row(report, fraction, "2")  # every density, 2 seeds each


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
