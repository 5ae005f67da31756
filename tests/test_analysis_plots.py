"""Figures are drawn and saved as PNG and PDF without changing matplotlib's global state."""
import subprocess
import sys

import matplotlib
import numpy as np

from ase_vdwcomposite.analysis import Table, Threshold, ensemble_table
from ase_vdwcomposite.plotting import (convergence_figure, measure_figure, save_figure,
                                       structure_figure)
from ase_vdwcomposite.build import random_composite


def protocol_table(seed, labels=("threshold_3nm", "threshold_10nm")):
    rng = np.random.default_rng(seed)
    t = np.arange(1.0, 281.0)
    strain = np.concatenate([np.linspace(0, 0.5, 21)[1:], np.full(120, 0.5),
                             np.linspace(0.5, 0, 21)[1:], np.zeros(120)])
    cols = {"frame": t - 1, "time": t, "strain": strain}
    for lab in labels:
        cols[f"{lab}:rhobar"] = 1e-6 * (1 + strain) * rng.uniform(0.9, 1.1, t.size)
        cols[f"{lab}:kbar"] = 2 - strain + rng.normal(0, 0.05, t.size)
    return Table(cols)


def test_measure_figures_runs_and_ensembles(tmp_path):
    run = protocol_table(0)
    fig = measure_figure(run, "rhobar")
    assert len([ax for ax in fig.axes if ax.get_visible()]) == 2
    assert fig.axes[0].get_yscale() == "log" and fig.axes[0].patches  # shaded ramps
    ens = ensemble_table([protocol_table(s) for s in range(4)])
    fig = measure_figure({"22 %": ens, "30 %": ens, "38 %": ens, "26 %": ens},
                         "inverse_kbar", labels=["threshold_3nm"], ncols=2)
    assert sum(ax.get_visible() for ax in fig.axes) == 4
    assert fig.axes[0].collections  # the standard-error band
    paths = save_figure(fig, tmp_path / "sub" / "inverse_kbar.png")
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_figures_say_what_their_bands_titles_and_axes_are():
    """A figure a scientist can put in a paper: the shaded bands are in the legend, panels are
    titled by the model, not its internal label, and the y axis carries the unit."""
    run = protocol_table(0, labels=("threshold_3nm", "simmons_1eV"))
    fig = measure_figure(run, "rhobar")
    first, second = fig.axes[:2]
    assert first.get_title() == "tunnelling threshold 3 nm"
    assert second.get_title() == "Simmons tunnelling, ΔE = 1 eV"
    legend = [t.get_text() for t in first.get_legend().get_texts()]
    assert legend == ["stretching (strain rising)", "releasing (strain falling)"]
    assert first.get_ylabel().endswith("(1/Å)") and second.get_ylabel().endswith("(1/(S·Å))")
    assert measure_figure(run, "kbar").axes[1].get_ylabel().endswith("(S)")


def test_structure_and_convergence(tmp_path):
    atoms = random_composite([15] * 10 + [5] * 10, area_fraction=0.3, seed=3)
    fig = structure_figure(atoms, Threshold(300.0))
    assert "clusters" in fig.axes[0].get_title()
    save_figure(fig, tmp_path / "structure")
    table = Table({"gtol": [1.0, 0.1, 0.01], "x:kbar": [0.5, 1.0, 2.0],
                   "x:rhobar": [1e-3, 1e-5, 1e-6]})
    fig = convergence_figure(table)
    assert fig.axes[0].get_xscale() == "log" and fig.axes[1].get_yscale() == "log"
    save_figure(fig, tmp_path / "convergence.pdf")
    assert (tmp_path / "convergence.png").is_file()


def test_no_global_matplotlib_state():
    before = dict(matplotlib.rcParams)
    measure_figure(protocol_table(1), "kbar")
    assert dict(matplotlib.rcParams) == before
    code = ("import sys, ase_vdwcomposite.plotting, ase_vdwcomposite.analysis; "
            "print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
