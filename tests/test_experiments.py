"""The paper's experiments: phenomena measures on known series, and the presets end to end on
tiny ensembles (local processes, a Dask LocalCluster, reruns, failures)."""
import csv
import json
import re
import shutil

import numpy as np
import pytest
from ase.io import read

from ase_vdwcomposite import units
from ase_vdwcomposite.analysis import Table
from ase_vdwcomposite.cli import main
from ase_vdwcomposite.experiments.phenomena import (
    Phases,
    growth_with_density,
    phenomena,
    run_phenomena,
    time_constant,
)
from ase_vdwcomposite.experiments.runs import StrainCase
from ase_vdwcomposite.testing import find_row

STEPS = (10, 60, 10, 60)


def synthetic(rise=4.0, tau=8.0, peak=0.5, noise=0.0, rng=None):
    """A ρ̄-like series of the protocol STEPS: linear rise, exponential decay with τ, a bump
    of relative height ``peak`` on release, decay again."""
    ph = Phases.from_steps(STEPS)
    t = np.arange(ph.end + 1, dtype=float)
    y = np.ones_like(t)
    y[:ph.ramp + 1] = 1 + (rise - 1) * t[:ph.ramp + 1] / ph.ramp
    th = t[ph.ramp:ph.hold + 1] - t[ph.ramp]
    y[ph.ramp:ph.hold + 1] = 1.5 + (rise - 1.5) * np.exp(-th / tau)
    top = y[ph.hold] * (1 + peak)
    y[ph.hold:ph.release + 1] = np.linspace(y[ph.hold], top, ph.release - ph.hold + 1)
    th = t[ph.release:] - t[ph.release]
    y[ph.release:] = 1.0 + (top - 1.0) * np.exp(-th / tau)
    if noise:
        y = y * (1 + noise * rng.normal(size=y.size))
    return t, y, ph


def test_run_phenomena_reads_rise_decay_and_peak_of_a_known_series():
    _, y, ph = synthetic(rise=4.0, peak=0.5)
    rise, end, decay, peak = run_phenomena(y, ph)
    assert rise == pytest.approx(4.0) and end == pytest.approx(4.0)
    assert decay == pytest.approx(1 - y[ph.hold] / 4.0)
    top = y[ph.hold] * 1.5  # the bump at the end of the release, relaxing towards 1
    assert peak == pytest.approx(top / y[-1] - 1) and peak > 0.5
    y_up = y.copy()
    y_up[ph.release:] = np.linspace(1.0, 2.0, ph.end - ph.release + 1)  # rises to the end
    assert run_phenomena(y_up, ph)[3] == 0.0
    y_inf = y.copy()
    y_inf[ph.ramp] = np.inf  # no network at full strain: ramp end and decay undefined, not 1
    assert np.isnan(run_phenomena(y_inf, ph)[1]) and np.isnan(run_phenomena(y_inf, ph)[2])
    y_mid = y.copy()
    y_mid[3] = 9.0  # the response peaks inside the ramp: rise sees it, the ramp end does not
    assert run_phenomena(y_mid, ph)[:2] == (pytest.approx(9.0), pytest.approx(4.0))
    with pytest.raises(ValueError, match="frames"):
        run_phenomena(y[:-1], ph)


def test_time_constant_recovers_tau_and_bootstrap_gives_its_spread():
    rng = np.random.default_rng(1)
    runs = [synthetic(tau=8.0, noise=0.01, rng=rng) for _ in range(8)]
    t, ph = runs[0][0], runs[0][2]
    tc = time_constant(t, np.array([r[1] for r in runs]), ph)
    assert tc.success
    assert tc.tau == pytest.approx(8.0, rel=0.05)
    assert 0 < tc.tau_error < 1.0


def test_time_constant_flags_a_tau_that_runs_away_in_a_resampling():
    """One run relaxes with τ = 8 s, the other drifts linearly (τ → ∞ alone): the mean fits,
    but the resamplings of the drifting run alone do not converge, so the error is infinite
    and the τ is flagged instead of carrying the spread of the resamplings that converged."""
    t, y, ph = synthetic(tau=8.0)
    drift = y.copy()
    for a, b in ((ph.ramp, ph.hold), (ph.release, ph.end)):
        drift[a:b + 1] = np.linspace(y[a], y[a] * 0.9, b - a + 1)
    tc = time_constant(t, np.array([y, drift]), ph)
    assert np.isfinite(tc.tau) and tc.tau_error == np.inf
    assert "error ≥ τ" in tc.meaningless(hold=60.0)
    alone = time_constant(t, np.array([drift, drift]), ph)
    assert alone.tau > 60.0 and "not resolved" in alone.meaningless(hold=60.0)


def test_phenomena_over_seeds_and_a_run_without_network():
    rng = np.random.default_rng(2)
    tables = []
    for k in range(5):
        t, y, ph = synthetic(rise=3.0 + 0.2 * k, noise=0.005, rng=rng)
        _, s, _ = synthetic(rise=10.0, tau=1.0)
        tables.append(Table({"time": t, "strain": np.zeros_like(t), "m:rhobar": y,
                             "bond_stress_sum": s}))
    tables[0]["m:rhobar"][0] = np.inf  # a start without any contact: rise undefined
    p = phenomena(tables, "m:rhobar", ph)
    assert p.rise.n == 4 and p.rise.excluded == 1
    assert p.rise.value == pytest.approx(np.exp(np.mean(np.log([3.2, 3.4, 3.6, 3.8]))), rel=0.02)
    expected = [run_phenomena(t["m:rhobar"], ph)[3] for t in tables]
    assert p.peak.value == pytest.approx(np.mean(expected)) and p.peak.value > 0.5
    assert p.tau_stress.tau == pytest.approx(1.0, rel=0.05)
    assert p.tau.tau > 3 * p.tau_stress.tau


def test_growth_with_density_is_the_weighted_slope():
    from ase_vdwcomposite.experiments.phenomena import Estimate
    peaks = [Estimate(0.1 + 2.0 * f, 0.01, 5) for f in (0.22, 0.26, 0.30, 0.38)]
    slope, err = growth_with_density([0.22, 0.26, 0.30, 0.38], peaks)
    assert slope == pytest.approx(2.0)
    assert 0 < err < 0.5
    assert np.isnan(growth_with_density([0.3], peaks[:1])[0])
    # a density without a seed-to-seed error keeps its weight (the largest of the others)
    mixed = peaks[:3] + [Estimate(0.1 + 2.0 * 0.38 + 0.05, float("nan"), 1)]
    xs = [0.22, 0.26, 0.30, 0.38]
    equal = np.polyfit(xs, [p.value for p in mixed], 1)[0]  # all errors 0.01: equal weights
    got = growth_with_density(xs, mixed)[0]
    assert got == pytest.approx(equal) and abs(got - 2.0) > 0.1  # the point is not ignored
    single = [Estimate(p.value, float("nan"), 1) for p in peaks]  # one seed each: no weights
    slope, err = growth_with_density([0.22, 0.26, 0.30, 0.38], single)
    assert slope == pytest.approx(2.0) and err == pytest.approx(0.0, abs=1e-9)


def test_strain_case_validates_and_keys_by_every_setting():
    a, b = StrainCase(0.30), StrainCase(0.30, area=1e5)
    assert a.key != b.key and a.key.startswith("f0.30-")
    # keys are stable (fields added later count only away from what the runs before them did):
    # runs from starts that were not verified minima (start_gtol None) and runs without the
    # ramp and hold predictors (predictor False) keep their old keys and are never mistaken
    # for the default's; nor do runs whose necks never yield (neck_strength None), nor runs at
    # a 4000 Å cutoff with its default smooth mode
    old = dict(neck_strength=None, cutoff=4000.0)
    assert StrainCase(0.30, **old).key == "f0.30-795a7c43" != a.key
    assert StrainCase(0.30, gtol=0.01, predictor=False, **old).key == "f0.30-89f4bd6b"
    assert StrainCase(0.30, gtol=0.01, start_gtol=None, predictor=False,
                      **old).key == "f0.30-bed8d50c"
    at_4000 = StrainCase(0.30, cutoff=4000.0)
    assert at_4000.key == "f0.30-06125303" != a.key
    assert StrainCase(0.30, start_gtol=1e-3).key != a.key
    with pytest.raises(ValueError, match="start_gtol"):
        StrainCase(0.3, start_gtol=0.0)
    assert StrainCase(0.30, cutoff=4000).key == at_4000.key  # an int is the same setting
    # the "auto" cutoff's tolerance is a setting of its own; beside a number it shapes nothing
    assert StrainCase(0.30, far_field_tol=1e-6).key != a.key
    assert StrainCase(0.30, cutoff=4000.0, far_field_tol=1e-6).key == at_4000.key
    assert StrainCase(0.30, cutoff=4000.0, cutoff_mode="truncate").key != at_4000.key
    from ase_vdwcomposite.experiments import Experiment
    with pytest.raises(ValueError, match="seed is given twice"):
        Experiment("strain", seeds=(1, 1))
    with pytest.raises(ValueError, match="one density"):
        Experiment("conduction-models", fractions=(0.22, 0.30))
    with pytest.raises(ValueError, match="fraction"):
        StrainCase(1.2)
    with pytest.raises(ValueError, match="steps"):
        StrainCase(0.3, steps=(1, 2, 3))


def read_csv(path, headers=None):
    """Rows keyed by bare column name (the header's ``[unit]`` split off)."""
    with open(path, encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if headers is not None:
            headers.extend(reader.fieldnames)
        return [{k.split(" [")[0]: v for k, v in row.items()} for row in reader]


TINY = ["--fractions", "0.30", "--seeds", "2", "--steps", "1,3,1,3", "-q"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny strain experiment, run once for the module (2 seeds, 8 steps)."""
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "strain", "--out", str(out), *TINY]) == 0
    return out


@pytest.mark.slow
def test_strain_preset_writes_report_tables_figure_and_runs(tiny):
    folder = tiny / "strain"
    headers = []
    rows = read_csv(folder / "ensemble_f0.30.csv", headers)
    assert len(rows) == 9  # frames 0..8
    for col in ("time [s]", "stress [MPa]", "rhobar [1/Å]", "sigmabar [Å]", "kbar"):
        assert col in headers  # units in the header; k̄ counts contacts
    for col in ("time", "strain", "kbar", "rhobar", "stress", "kbar_sem", "rhobar_sem",
                "stress_sem"):
        assert col in rows[0]
    ph = Phases.from_steps((1, 3, 1, 3))  # the phases are the frames the runner wrote
    strain = [float(r["strain"]) for r in rows]
    assert strain[ph.ramp] == pytest.approx(0.5) and strain[ph.hold] == pytest.approx(0.5)
    assert strain[ph.release] == 0.0 and strain[ph.end] == 0.0
    stress = [float(r["stress"]) for r in rows]  # MPa: stretched, relaxing during the hold
    assert stress[0] == 0.0 and stress[ph.ramp] > stress[ph.hold] > 0
    assert float(rows[-1]["n_runs"]) == 2
    report = (folder / "report.md").read_text()
    assert find_row(report, "0.30", "2") and "strain.png" in report  # the phenomena row
    assert "vdwcomposite paper strain" in report
    assert (folder / "strain.png").stat().st_size > 10_000
    runs = sorted((tiny / "runs").glob("*/seed*.traj"))
    assert len(runs) == 2
    marker = json.loads(runs[0].with_suffix(".done.json").read_text())
    assert marker["result"]["frames"] == 9


@pytest.mark.slow
def test_rerun_skips_finished_members_and_other_presets_reuse_the_runs(tiny, capsys):
    runs = sorted((tiny / "runs").glob("*/seed*.traj"))
    stamp = [p.stat().st_mtime_ns for p in runs]
    argv = ["paper", "stress-vs-resistivity", "--out", str(tiny), *TINY[:-1]]
    assert main(argv) == 0
    cap = capsys.readouterr()
    err = cap.err
    assert "strain runs: 2 members" in err and "0 ran, 2 skipped" in err
    last = cap.out.strip().splitlines()[-1]  # names everything it wrote, not only the report
    assert "report.md" in last and "stress_vs_resistivity.png" in last and "runs" in last
    assert [p.stat().st_mtime_ns for p in runs] == stamp
    report = (tiny / "stress-vs-resistivity" / "report.md").read_text()
    assert "Prony fits" in report
    header = find_row(report, "quantity")
    row = find_row(report, "Σ|σ_b| (MPa)", "1", "1")  # the stress, one term, first hold
    assert row is not None and len(row) == len(header)  # the | in Σ|σ_b| is escaped
    tau = row[header.index("τᵢ (s)")]
    assert re.fullmatch(r"[0-9.e+-]+ ± [0-9.e+-]+", tau), tau
    assert main(["paper", "conduction-models", "--out", str(tiny), *TINY]) == 0
    report = (tiny / "conduction-models" / "report.md").read_text()
    for label in ("threshold_0.6nm", "threshold_100nm", "simmons_1eV", "simmons_4eV"):
        assert find_row(report, label), label


@pytest.mark.slow
def test_dask_cluster_gives_the_same_tables_as_local_processes(tiny, tmp_path):
    # the cluster reruns one member (the other is reused from the local run's files): its
    # frames and the ensemble table must equal the local processes'
    distributed = pytest.importorskip("distributed")
    shutil.copytree(tiny / "runs", tmp_path / "runs")
    member = sorted((tmp_path / "runs").glob("*/seed02.traj"))[0]
    for path in member.parent.glob("seed02.*"):
        path.unlink()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        assert main(["paper", "strain", "--out", str(tmp_path), "--scheduler",
                     cluster.scheduler_address, *TINY]) == 0
    local = read(tiny / "runs" / member.parent.name / "seed02.traj", ":")
    ours = read(member, ":")
    assert len(ours) == len(local) == 9
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(ours, local))
    table = (tiny / "strain" / "ensemble_f0.30.csv").read_text()
    assert (tmp_path / "strain" / "ensemble_f0.30.csv").read_text() == table


def test_a_bad_setting_is_refused_before_any_member_runs(tmp_path, capsys):
    status = main(["paper", "strain", "--out", str(tmp_path / "out"), "--method", "bogus",
                   "--retries", "1", *TINY[:-1]])
    assert status == 2
    assert "method must be one of" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # no folder, no report: nothing ran


@pytest.mark.slow
def test_system1_quick_minimisation_lowers_rhobar(tmp_path):
    assert main(["paper", "system1", "--quick", "--out", str(tmp_path), "--gtols", "0.5,0.1",
                 "-q"]) == 0
    folder = tmp_path / "system1"
    report = (folder / "report.md").read_text()
    assert find_row(report, "start") and find_row(report, "first below gtol", "0.1")
    assert find_row(report, "verified minimum (1/1)")
    assert (folder / "system1_structure.png").exists() and (folder / "system1_gtol.png").exists()
    from ase.io import read
    frames = read(next((folder / "runs").glob("*/seed01.traj")), ":")  # runs/<settings>/
    assert [f.info["gtol"] for f in frames[:-1]] == [np.inf, 0.5, 0.1]
    assert [f.info["gradient_norm"] <= g for f, g in zip(frames[1:3], (0.5, 0.1))] == [1, 1]
    assert frames[-1].info["verified"] and frames[-1].info["gradient_norm"] <= 1e-5
    energies = [f.get_potential_energy() for f in frames]
    assert energies[-1] < energies[2] < energies[0]  # the minimum lies below the gtol stops
    # other checkpoints are another run, not the cached one
    assert main(["paper", "system1", "--quick", "--out", str(tmp_path), "--gtols", "0.5",
                 "-q"]) == 0
    assert len(list((folder / "runs").glob("*/seed01.traj"))) == 2
    assert "| 0.1 |" not in (folder / "report.md").read_text()


def test_bad_experiment_name_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["paper", "nonsense"])
    assert "invalid choice" in capsys.readouterr().err


def test_the_report_flags_fits_that_mean_nothing_instead_of_printing_them():
    from ase_vdwcomposite.experiments.phenomena import Estimate, TimeConstant
    from ase_vdwcomposite.experiments.report import _change, _tau

    good = TimeConstant(9.0, 0.9, (0.5, 0.5), 0.01, True)
    assert good.meaningless(120.0) is None and _tau(good, 120.0) == str(good)
    cases = {"beyond": TimeConstant(800.0, 50.0, (), 0.0, True),
             "ill-conditioned": TimeConstant(9.0, 12.0, (), 0.0, True),
             "did not converge": TimeConstant(9.0, 0.1, (), 0.0, False),
             "no fit": TimeConstant(np.nan, np.nan, (), np.nan, False)}
    for word, tc in cases.items():
        assert word in tc.meaningless(120.0)
        cell = _tau(tc, 120.0)
        assert cell.startswith("—") and word in cell and "±" not in cell
    assert "no rise" in _change(Estimate(0.4, 0.05, 20), rise=True)
    assert "a fall" in _change(Estimate(0.4, 0.05, 20)) and "a rise" in _change(
        Estimate(3.0, 0.05, 20))


def test_summary_columns_with_their_units_in_order():
    from ase_vdwcomposite.experiments.paper import summary_table
    run = Table({"time": [0.0, 1.0], "strain": [0.0, 0.1], "m:kbar": [1.0, 2.0],
                 "m:rhobar": [1.0, 2.0], "m:sigmabar": [1.0, 0.5],
                 "bond_stress_sum": [0.0, 1e-6]})
    for unit, g in (("1", ""), ("S", "S")):
        s = summary_table([run, run], "m", unit)
        rho, sig = ("1/Å", "Å") if unit == "1" else ("1/(S·Å)", "S·Å")
        want = ["time [s]", "strain"]
        for name, u in (("kbar", g), ("inverse_kbar", f"1/{g}" if g else ""), ("rhobar", rho),
                        ("log10_rhobar", ""), ("sigmabar", sig), ("stress", "MPa")):
            want += [f"{name} [{u}]" if u else name, f"{name}_sem [{u}]" if u else f"{name}_sem"]
        assert [s.header(n) for n in s.names] == want + ["n_runs"]
        assert s["stress"][1] == pytest.approx(1e-6 / units.MPa)


def test_dim_3_selects_the_3d_strain_study_and_refuses_the_2d_experiments():
    from ase_vdwcomposite.cli import parser
    from ase_vdwcomposite.cli.paper import experiment_from_args
    from ase_vdwcomposite.experiments import Experiment
    from ase_vdwcomposite.experiments.runs import FRACTIONS_3D
    args = parser().parse_args(["paper", "strain", "--dim", "3", "--quick", "-o", "x"])
    exp = experiment_from_args(args, "strain")
    assert exp.dim == 3 and exp.fractions == FRACTIONS_3D
    assert exp.folder.name == "strain-3d" and all(c.dim == 3 for c in exp.cases())
    assert Experiment("strain").folder.name == "strain" and Experiment("strain").dim == 2
    with pytest.raises(ValueError, match="2D experiment"):
        Experiment("system1", case={"dim": 3})
    with pytest.raises(ValueError, match="dim must be 2 or 3"):
        Experiment("strain", case={"dim": 4})


@pytest.mark.slow
def test_strain_study_in_3d_writes_its_own_report_with_volume_fractions(tmp_path):
    from ase.io import read
    from ase_vdwcomposite.experiments import Experiment
    from ase_vdwcomposite.experiments.paper import run_experiment
    exp = Experiment("strain", out=tmp_path, fractions=(0.12,), seeds=(1,), steps=(1, 2, 1, 2),
                     progress=False, case={"dim": 3, "mixture": ((6, 8), (6, 4))})
    path, failed = run_experiment(exp)
    assert not failed and path == tmp_path / "strain-3d" / "report.md"
    report = path.read_text()
    assert "3D" in report and "volume fraction" in report and find_row(report, "0.12", "1")
    rows = read_csv(tmp_path / "strain-3d" / "ensemble_f0.12.csv")
    assert len(rows) == 7 and float(rows[1]["strain"]) == pytest.approx(0.5)
    assert float(rows[1]["stress"]) > 0.0 and float(rows[0]["kbar"]) > 0
    frames = read(next((tmp_path / "runs").glob("*/seed01.traj")), ":")
    assert len(frames) == 7 and all(tuple(f.pbc) == (True, True, True) for f in frames)
    # isochoric uniaxial in 3D: λ, 1/√λ, 1/√λ at the peak, the volume kept
    c0, c1 = frames[0].cell.lengths(), frames[1].cell.lengths()
    assert c1 / c0 == pytest.approx([1.5, 1.5**-0.5, 1.5**-0.5], rel=1e-9)
    assert np.ptp(frames[1].positions[:, 2]) > 1000.0  # a 3D scene, not a flat one
