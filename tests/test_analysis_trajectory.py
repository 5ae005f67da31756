"""Trajectory tables, CSV files and ensembles."""
import numpy as np
import pytest
from ase.io import Trajectory
from conftest import drifting_frames, write_run

from ase_vdwcomposite.analysis import (Simmons, Table, Threshold, analyze_ensemble,
                                       analyze_trajectory, ensemble_table, network_measures)


def test_table_matches_frame_by_frame_measures(tmp_path):
    frames = write_run(tmp_path / "run.traj", seed=1)
    models = [Threshold(30.0), Threshold(1000.0)]
    table = analyze_trajectory(tmp_path / "run.traj", models, csv=tmp_path / "run.csv")
    assert len(table) == 6 and table.labels() == ["threshold_3nm", "threshold_100nm"]
    np.testing.assert_array_equal(table["time"], np.arange(6.0))
    np.testing.assert_allclose(table["strain"], [0, 0.1, 0.2, 0.3, 0.3, 0.3])
    assert np.isnan(table["stress_xx"][2]) and np.isnan(table["energy"][2])
    assert table["stress_xz"][3] == pytest.approx(4e-6 + 3e-7)
    assert table["energy"][4] == -4.0
    for k, atoms in enumerate(frames):
        for model in models:
            m = network_measures(atoms, model)
            for key, value in m.items():
                got = table[f"{model.label}:{key}"][k]
                assert got == pytest.approx(float(value), rel=1e-12), (k, key)
    back = Table.read_csv(tmp_path / "run.csv")
    assert back.names == table.names
    for name in table.names:
        np.testing.assert_array_equal(back[name], table[name])  # full precision, nan, inf
    with open(tmp_path / "run.csv", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    # every column with a unit carries it in the header; the names in code stay bare
    for col in ("time [s]", "energy [eV]", "stress_xx [eV/Å³]", "threshold_3nm:rhobar [1/Å]",
                "threshold_3nm:sigmabar [Å]", "threshold_3nm:kbar", "strain", "frame"):
        assert col in header, col
    assert [back.unit(n) for n in back.names] == [table.unit(n) for n in table.names]


def test_units_follow_the_conduction_model_and_the_ensemble(tmp_path):
    paths = [tmp_path / f"seed{s}.traj" for s in range(2)]
    for s, p in enumerate(paths):
        write_run(p, seed=20 + s, n_frames=2)
    simmons = Simmons(1.0)
    ens, runs = analyze_ensemble(paths, simmons, csv=tmp_path / "ens.csv")
    lab = simmons.label
    assert runs[0].unit(f"{lab}:kbar") == "S" and runs[0].unit(f"{lab}:rhobar") == "1/(S·Å)"
    assert ens.unit(f"{lab}:sigmabar:mean") == ens.unit(f"{lab}:sigmabar:sem") == "S·Å"
    assert ens.unit("time") == "s" and ens.unit("n_runs") == ""
    back = Table.read_csv(tmp_path / "ens.csv")
    assert back.names == ens.names and back.unit(f"{lab}:kbar:mean") == "S"
    with pytest.raises(KeyError, match="no column"):
        back.unit("nope")


def test_missing_protocol_gives_nan_columns(tmp_path):
    path = tmp_path / "bare.traj"
    frames = drifting_frames(3, seed=2)
    with Trajectory(str(path), "w") as traj:
        for k, atoms in enumerate(frames):
            if k == 1:
                atoms.info["time"] = 5.0
                atoms.info["gtol"] = 0.01
            traj.write(atoms)
    table = analyze_trajectory(path)
    assert np.isnan(table["time"][[0, 2]]).all() and table["time"][1] == 5.0
    assert table["gtol"][1] == 0.01 and np.isnan(table["stress_yy"]).all()
    assert np.isnan(table["strain"]).all() and np.isnan(table["energy"]).all()
    assert "radius" not in table.names
    assert table.names[:4] == ["frame", "time", "strain", "stretch"] and "gtol" in table.names


def test_duplicate_labels_and_bad_frames(tmp_path):
    write_run(tmp_path / "run.traj", seed=3, n_frames=2)
    with pytest.raises(ValueError, match="share the label"):
        analyze_trajectory(tmp_path / "run.traj", [Threshold(30), Threshold(30.0)])
    table = analyze_trajectory(tmp_path / "run.traj", {"a": Threshold(30), "b": Threshold(30)})
    np.testing.assert_array_equal(table["a:kbar"], table["b:kbar"])
    with pytest.raises(ValueError) as info:
        analyze_trajectory(tmp_path / "run.traj", radius=-1.0)
    assert "radius" in str(info.value)


def test_ensemble_mean_and_standard_error(tmp_path):
    paths = [tmp_path / f"seed{s}.traj" for s in range(3)]
    for s, p in enumerate(paths):
        write_run(p, seed=10 + s)
    ens, runs = analyze_ensemble(paths, Threshold(1000.0), csv=tmp_path / "ens.csv")
    col = "threshold_100nm:kbar"
    stack = np.stack([r[col] for r in runs])
    np.testing.assert_allclose(ens[col + ":mean"], stack.mean(axis=0), rtol=1e-14)
    np.testing.assert_allclose(ens[col + ":sem"], stack.std(axis=0, ddof=1) / np.sqrt(3),
                               rtol=1e-12)
    np.testing.assert_array_equal(ens["time"], runs[0]["time"])
    assert np.isnan(ens["stress_xx:mean"][2]) and ens["n_runs"][0] == 3
    assert Table.read_csv(tmp_path / "ens.csv").names == ens.names


def test_ensemble_handles_inf_and_rejects_mismatched_runs():
    a = Table({"time": [0, 1], "x:rhobar": [1.0, np.inf]})
    b = Table({"time": [0, 1], "x:rhobar": [3.0, 2.0]})
    ens = ensemble_table([a, b])
    assert ens["x:rhobar:mean"][0] == 2.0 and ens["x:rhobar:mean"][1] == np.inf
    assert ens["x:rhobar:sem"][0] == pytest.approx(1.0) and np.isnan(ens["x:rhobar:sem"][1])
    with pytest.raises(ValueError, match="run 1 has 3 rows"):
        ensemble_table([a, Table({"time": [0, 1, 2]})])
    with pytest.raises(ValueError, match="time 2.0 at row 1"):
        ensemble_table([a, Table({"time": [0, 2], "x:rhobar": [1, 1]})])


def test_old_names_are_read_only_from_files_without_units(tmp_path):
    """``stress`` was the frames' bond-stress sum before it was renamed; a file with units is
    today's, where a ``stress [MPa]`` column (the summary tables') keeps its name."""
    (tmp_path / "old.csv").write_text("time,stress\n0,1e-6\n")
    old = Table.read_csv(tmp_path / "old.csv")
    assert old.names == ["time", "bond_stress_sum"]
    Table({"time": [0.0], "stress": [1.0]}, {"time": "s", "stress": "MPa"}).write_csv(
        tmp_path / "new.csv")
    new = Table.read_csv(tmp_path / "new.csv")
    assert new.names == ["time", "stress"] and new.unit("stress") == "MPa"
