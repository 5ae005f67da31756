"""The README's two commands stay true: CI runs the test command verbatim."""
from pathlib import Path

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
    assert "pytest" in tests and "examples/" in main
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests in ci


def test_main_command_names_existing_example():
    main = sh_blocks((ROOT / "README.md").read_text())[0]
    script = next(w for w in main.split() if w.startswith("examples/"))
    assert (ROOT / script).is_file()


def test_main_job_runs_and_writes_its_figure(tmp_path):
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
