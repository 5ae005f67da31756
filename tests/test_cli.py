"""The vdwcomposite command line."""
import re
import subprocess
import sys
from importlib.metadata import entry_points

import pytest
from ase.io import read

from ase_vdwcomposite.cli import main
from ase_vdwcomposite.gui import CONFIG


def test_console_script_is_registered():
    (ep,) = entry_points(group="console_scripts", name="vdwcomposite")
    assert ep.value == "ase_vdwcomposite.cli:main"


def test_build_writes_structure_picture_and_summary(tmp_path, capsys):
    out = tmp_path / "s.traj"
    png = tmp_path / "s.png"
    assert main(["build", "--fraction", "0.30", "--seed", "1", "-o", str(out),
                 "--png", str(png)]) == 0
    text = capsys.readouterr().out
    # the summary names the counts, the mixture, the fraction, the seed and the cell in nm
    # (content, whatever the punctuation around it)
    for pattern in (r"\b500 particles\b", r"\b50 aggregates\b", r"25\s*×\s*15", r"25\s*×\s*5\b",
                    r"fraction\s*0\.300\b", r"seed\s*1\b", r"3618\.0\s*×\s*3618\.0\s*nm",
                    r"\b2D\b", r"lz\s*=\s*100\s*nm", r"radius\s*50\s*nm"):
        assert re.search(pattern, text), pattern
    atoms = read(out)
    assert len(atoms) == 500 and atoms.info["seed"] == 1
    assert png.stat().st_size > 10000


def test_build_errors_are_clear(tmp_path, capsys):
    # random placement fails, then compression jams: both named (8 aggregates jam as 40 do)
    assert main(["build", "--mixture", "8x15", "--fraction", "0.6", "--max-attempts", "20",
                 "--seed", "1", "-o", str(tmp_path / "x.traj")]) == 2
    err = capsys.readouterr().err
    assert "placed 2 of 8 aggregates" in err and "jammed" in err
    with pytest.raises(SystemExit):
        main(["build", "--mixture", "25y15", "--fraction", "0.3"])
    assert "COUNTxSIZE" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="exactly one"):
        main(["build"])


def test_build_compresses_on_request_and_shows_its_progress(tmp_path, capsys):
    out = tmp_path / "dense.traj"
    assert main(["build", "--mixture", "12x15,12x5", "--fraction", "0.46", "--seed", "2",
                 "--placement", "compress", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    steps = re.findall(r"compressing, step (\d+): area fraction (0\.\d+)", captured.err)
    assert len(steps) >= 3
    fractions = [float(f) for _, f in steps]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(0.46, abs=1e-4)
    atoms = read(out)
    assert atoms.info["builder"]["placement"] == "compress"
    assert re.search(r"fraction\s*0\.460\b", captured.out)


def test_view_prints_the_gui_config(tmp_path, capsys):
    out = subprocess.run([sys.executable, "-m", "ase_vdwcomposite.cli", "view",
                          "--print-config"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == str(CONFIG)
    assert main(["view", "--print-config", "--radius", "250"]) == 0
    assert '{"C": 250.0}' in open(capsys.readouterr().out.strip()).read()
