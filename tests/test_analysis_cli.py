"""The ``analyze`` command: options, files written, errors, registration."""
import argparse

from conftest import write_run

from ase_vdwcomposite.analysis import Simmons, Table
from ase_vdwcomposite.cli import main
from ase_vdwcomposite.cli.analyze import models_from_args, register


def test_cli_single_and_ensemble(tmp_path, capsys):
    paths = [tmp_path / f"seed{s}.traj" for s in range(2)]
    for s, p in enumerate(paths):
        write_run(p, seed=20 + s, n_frames=4, drift=0.0)  # no overlaps: Simmons applies
    assert main(["analyze", str(paths[0]), "--threshold", "30", "1000", "--simmons", "1",
                 "--simmons-threshold", "1000"]) == 0
    assert "4 frames" in capsys.readouterr().out
    table = Table.read_csv(tmp_path / "seed0.csv")
    assert {"threshold_3nm:rhobar", "simmons_1eV:rhobar"} <= set(table.names)
    assert main(["analyze", *map(str, paths), "--outdir", str(tmp_path / "out"),
                 "--ensemble", str(tmp_path / "ens.csv"), "--plot", str(tmp_path / "fig"),
                 "--measure", "kbar", "-q"]) == 0
    assert (tmp_path / "out" / "seed1.csv").is_file() and (tmp_path / "ens.csv").is_file()
    assert (tmp_path / "fig.png").is_file() and (tmp_path / "fig.pdf").is_file()
    assert main(["analyze", str(tmp_path / "missing.traj")]) == 2
    assert "no trajectory" in capsys.readouterr().err
    assert main(["analyze", *map(str, paths), "-o", str(tmp_path / "x.csv")]) == 2


def test_register_adds_the_subcommand():
    parser = argparse.ArgumentParser(prog="vdwcomposite")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["analyze", "run.traj", "--simmons", "1", "4", "--area", "50"])
    assert args.command == "analyze" and callable(args.func)
    models = models_from_args(args)
    assert [type(m) for m in models] == [Simmons, Simmons] and models[1].area == 50.0
