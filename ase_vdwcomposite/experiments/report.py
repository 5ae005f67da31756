"""Figures and the Markdown report of an experiment (``<out>/<experiment>/report.md``).

Figures are ``matplotlib.figure.Figure`` objects (no pyplot state), written as small PNGs.
"""
import numpy as np
from matplotlib.figure import Figure

from ..analysis.plots import SYMBOLS, model_title, shade_protocol
from .phenomena import Phases, fit_holds

#: PNG resolution: 10-inch figures are 1500 px wide, what a paper or a slide needs.
DPI = 150


def _save(fig, path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _band(ax, t, y, e, **kw):
    line, = ax.plot(t, y, **kw)
    if e is not None and np.isfinite(e).any():
        ax.fill_between(t, y - e, y + e, color=line.get_color(), alpha=0.2, lw=0)
    return line


def _geo(summary):
    """Geometric mean of ρ̄ over runs and its ±1 SEM band (from the mean of log10 ρ̄)."""
    m, e = summary["log10_rhobar"], summary["log10_rhobar_sem"]
    e = np.where(np.isfinite(e), e, 0.0)
    return 10.0 ** m, 10.0 ** (m - e), 10.0 ** (m + e)


def _geo_band(ax, t, summary, relative=False, alpha=0.2, **kw):
    """The geometric-mean ρ̄ and its band; ``relative`` divides both by the first value."""
    y, lo, hi = _geo(summary)
    scale = y[0] if relative else 1.0
    line, = ax.plot(t, y / scale, **kw)
    ax.fill_between(t, lo / scale, hi / scale, color=line.get_color(), alpha=alpha, lw=0)
    return line


# --- strain ------------------------------------------------------------------------------------
def strain_figure(cases, label):
    """The paper's Figure 4: 1/k̄ and ρ̄ against time per density (mean ± SEM over seeds;
    ρ̄ as the geometric mean)."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for c in cases:
        s = c["summaries"][label]
        name = f"{c['case'].fraction:.0%} ({len(c['runs'])} seeds)"
        _band(ax1, s["time"], s["inverse_kbar"], s["inverse_kbar_sem"], label=name)
        _geo_band(ax2, s["time"], s, label=name)
    s = cases[0]["summaries"][label]
    for ax in (ax1, ax2):
        shade_protocol(ax, s["time"], s["strain"])
        ax.set_xlabel("time (s)")
    ax1.set_ylabel(SYMBOLS["inverse_kbar"] + ", mean ± SEM over seeds")
    ax2.set_ylabel(SYMBOLS["rhobar"] + " (Å⁻¹), geometric mean ± SEM")
    ax2.set_yscale("log")
    ax1.legend(fontsize=8)
    ax1.set_title(f"connectivity ({model_title(label)})", fontsize=10)
    ax2.set_title(f"resistivity measure ({model_title(label)})", fontsize=10)
    return fig


def prony_fits(t, y, phases, terms=(1, 2)):
    """{n: PronyFit or None} over the holds of the ensemble mean ``y``."""
    return {n: fit_holds(t, y, phases, n) for n in terms}


def stress_figure(case, label, phases, fits):
    """The paper's Figure 6: total bond stress and ρ̄ against time with their Prony fits."""
    s = case["summaries"][label]
    t = s["time"]
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    _band(ax1, t, s["stress"], s["stress_sem"], label="Σ|σ_b| (mean ± SEM)", color="C0")
    _band(ax2, t, s["rhobar"], s["rhobar_sem"], label=SYMBOLS["rhobar"] + " (mean ± SEM)",
          color="C3")
    for ax, key in ((ax1, "stress"), (ax2, "rhobar")):
        f = fits[key].get(1)
        if f is not None:
            for k, (a, b) in enumerate(f.segments):
                tt = np.linspace(a, b, 200)
                ax.plot(tt, f.predict(tt, k), "k--", lw=1,
                        label="Prony fit, 1 term" if k == 0 else None)
        shade_protocol(ax, t, s["strain"])
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=8)
    ax1.set_ylabel("total bond stress Σ|σ_b| (MPa)")
    ax2.set_ylabel(SYMBOLS["rhobar"] + " (Å⁻¹)")
    fig.suptitle(f"{case['case'].fraction:.0%} area fraction, {len(case['runs'])} seeds, "
                 f"{model_title(label)}", fontsize=10)
    return fig


def models_figure(case, models):
    """The paper's Figure 7: ρ̄/ρ̄(0) and (1/k̄)/(1/k̄)(0) against time for each model."""
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for label in models:
        s = case["summaries"][label]
        _geo_band(ax1, s["time"], s, relative=True, alpha=0.15, label=model_title(label))
        ik = s["inverse_kbar"]
        ax2.plot(s["time"], ik / ik[0], label=model_title(label))
    s = case["summaries"][next(iter(models))]
    for ax in (ax1, ax2):
        shade_protocol(ax, s["time"], s["strain"])
        ax.set_xlabel("time (s)")
        ax.set_yscale("log")
    ax1.set_ylabel(r"$\bar{\rho}/\bar{\rho}(0)$, geometric mean")
    ax2.set_ylabel(r"$(1/\bar{k})\,/\,(1/\bar{k})(0)$")
    ax1.legend(fontsize=7)
    fig.suptitle(f"{case['case'].fraction:.0%} area fraction, {len(case['runs'])} seeds",
                 fontsize=10)
    return fig


def system1_figures(result):
    """Figure 2 (structure before and after minimisation, first seed) and Figure 3 (k̄ and ρ̄
    against gtol — the first state below each — down to the verified minimum, every seed and
    the mean)."""
    from ase.io import read

    from ..plot import plot_structure
    seed = min(result["tables"])
    frames = read(result["paths"][seed], ":")
    f2 = Figure(figsize=(10, 5), layout="constrained")
    a, b = f2.subplots(1, 2)
    plot_structure(frames[0], ax=a, title="random sequential adsorption")
    last = frames[-1].info
    what = "verified minimum" if last.get("verified") else "end of the run"
    plot_structure(frames[-1], ax=b, title=f"{what} (‖g‖ = {last['gradient_norm']:.2g} eV/Å)")
    f3 = Figure(figsize=(10, 3.8), layout="constrained")
    axes = f3.subplots(1, 2)
    gt, k, r = _system1_columns(result)
    for ax, vals, name in ((axes[0], k, SYMBOLS["kbar"] + " (mean weighted degree, 3 nm)"),
                           (axes[1], r, SYMBOLS["rhobar"] + " (Å⁻¹, 3 nm)")):
        ax.plot(gt, vals.T, color="0.7", lw=0.8)
        if vals is r:
            with np.errstate(divide="ignore"):
                m = 10 ** np.nanmean(np.log10(vals), axis=0)
        else:
            m = np.nanmean(vals, axis=0)
        ax.plot(gt[:-1], m[:-1], "o-", color="C3",
                label="mean" + (" (geometric)" if vals is r else "") + ", first state "
                "below gtol")
        ax.plot(gt[-1:], m[-1:], "*", ms=12, color="C3", label="verified minimum")
        ax.set_xscale("log")
        ax.invert_xaxis()
        ax.set_xticks(gt, ["start"] + [f"{g:g}" for g in gt[1:-1]] + ["min"], minor=False)
        ax.minorticks_off()
        ax.set_xlabel("gtol, eV/Å (0.01 eV/nm = 1e-3 eV/Å)")
        ax.set_ylabel(name)
        ax.legend(fontsize=7)
    axes[1].set_yscale("log")
    return f2, f3


def _system1_columns(result):
    """x positions (start one decade above the first checkpoint, the minimum one below the
    last), k̄ and ρ̄ per seed (rows) and frame (columns)."""
    label = result["label"]
    seeds = sorted(result["tables"])
    stages = result["stages"][seeds[0]]
    gt = np.array([np.nan] + [s["gtol"] for s in stages[:-1]] + [np.nan])
    gt[0] = gt[1] * 10
    gt[-1] = gt[-2] / 10
    k = np.array([result["tables"][s][f"{label}:kbar"] for s in seeds])
    r = np.array([result["tables"][s][f"{label}:rhobar"] for s in seeds])
    return gt, k, r


# --- Markdown ----------------------------------------------------------------------------------
def _fmt(x, digits=3):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def _pm(v, e, digits=3):
    if not np.isfinite(v):
        return "n/a"
    return f"{v:.{digits}g} ± {e:.2g}" if np.isfinite(e) else f"{v:.{digits}g}"


def _ratio(e):
    if not np.isfinite(e.value):
        return "n/a"
    err = f" (×10^±{e.error:.2g})" if np.isfinite(e.error) else ""
    return f"{e.value:.3g}{err}" + (f", {e.excluded} without a network" if e.excluded else "")


def _tau(tc, hold):
    """A τ cell, or why the fit means nothing (the fitted value in brackets)."""
    why = tc.meaningless(hold)
    if why is None:
        return str(tc)
    fitted = f"; fitted {tc.tau:.3g} s" if np.isfinite(tc.tau) else ""
    return f"— ({why}{fitted})"


def _change(e, rise=False):
    """A ratio to the start with its sign spelled out: a 'rise' below 1 is a fall."""
    text = _ratio(e)
    if not np.isfinite(e.value):
        return text
    if rise and e.value <= 1.0:
        return f"{text}: no rise"
    return f"{text}, {'a rise' if e.value > 1 else 'a fall'}"


def _phenomena_table(cases, label, hold):
    rows = ["| area fraction | seeds | 1. peak ρ̄ in the ramp / ρ̄(0) | 1. ρ̄(ramp end) / ρ̄(0) | "
            "2. decay of ρ̄ in hold 1 | 5. τ ρ̄ (s) | 5. τ stress (s) | 3. secondary peak of "
            "ρ̄ | 1. peak 1/k̄ in the ramp / 1/k̄(0) | 3. secondary peak of 1/k̄ |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        p, q = c["phenomena"][label]
        rows.append(f"| {c['case'].fraction:.2f} | {p.runs} | {_change(p.rise, True)} | "
                    f"{_change(p.ramp_end)} | {_pm(p.decay.value, p.decay.error)} | "
                    f"{_tau(p.tau, hold)} | {_tau(p.tau_stress, hold)} | "
                    f"{_pm(p.peak.value, p.peak.error)} | {_change(q.rise, True)} | "
                    f"{_pm(q.peak.value, q.peak.error)} |")
    return "\n".join(rows)


MEASURES = """**Measures.** The network has one node per aggregate; two aggregates are joined by every
pair of their particles whose surface gap lies below the tunnelling threshold (3 nm here), each
such contact of conductance g.  **k̄** = 2 Σ_{i<j} g_ij / n, the weighted average degree
(contacts per aggregate, unit g).  **σ̄** = Σ_{i<j} r_ij / R_eff(i, j), the effective
conductances between all pairs of aggregates weighted by their distance (g·Å); **ρ̄** = 1/σ̄,
the resistivity measure ((g·Å)⁻¹; ∞ without a network).  **Σ|σ_b|** = the total stress of
the viscoelastic bonds (MPa).  The numbered columns are the paper's claims: (1) a large change
under strain, with its sign; (2) decay at constant strain; (3) a secondary peak on release,
(4) growing with density (below the table); (5) distinct time constants of ρ̄ and of the bond
stress."""


DEFINITIONS = """Definitions (computed by `ase_vdwcomposite.experiments.phenomena`, per seed,
then summarised over seeds): **rise** = the largest ρ̄ during the ramp / ρ̄ at the start, and
the same at the end of the ramp (geometric means over seeds, uncertainty as
×10^±SEM(log10); "fall" when below 1); **decay** = 1 − ρ̄(end of hold 1)/ρ̄(end of ramp) (mean
± SEM); **τ** = relaxation time of a one-term Prony series fitted over both holds (shared τ)
to the ensemble mean, ± the standard deviation over 50 bootstrap resamplings of the seeds (the
fit's own error where marked: fewer than two resamplings could be fitted); a τ is not printed
but flagged when the fit did not converge, when τ exceeds the hold (the decay is not resolved)
or when its error is as large as τ; **secondary peak** = the largest ρ̄ from the end of the
release (strain back at 0) on / ρ̄ at the end of the second hold − 1 (0: no transient peak;
mean ± SEM); the same for 1/k̄."""


def _quick_note(exp):
    """What a run smaller than the paper's can and cannot show."""
    from .runs import PAPER_STEPS
    if tuple(exp.steps) == tuple(PAPER_STEPS) and len(exp.seeds) >= 20:
        return []
    a, b, c, d = exp.steps
    return [f"**A small run** ({len(exp.seeds)} seed(s) instead of 20, steps {a}/{b}/{c}/{d} "
            "instead of 20/120/20/120).  It shows that the whole "
            "pipeline runs and the direction of the changes under strain and on release.  It "
            "cannot show their size with a meaningful error (a standard error over "
            f"{len(exp.seeds)} seed(s) is not one), nor time constants longer than its "
            f"{b} s holds, nor a growth with density beyond the noise; run "
            "`vdwcomposite paper strain` for those.", ""]


def write(exp, result):
    """Write ``report.md`` (and the figures) for ``exp``; returns its path."""
    folder = exp.folder
    lines = [f"# `{exp.name}`", "", f"Command: `{command_line(exp)}`", "",
             f"Wall time of this invocation: {result['wall_time']:.1f} s.", ""]
    for what, ran, reused, failed, seconds in result.get("members", []):
        lines.append(f"- {what}: {ran} run now, {reused} reused from an earlier invocation"
                     + (f", {failed} failed" if failed else "")
                     + f"; {seconds:.0f} s of member wall time in all")
    lines.append("")
    if result["failed"]:
        lines += ["**Failed members** (retried, then left out of every table below):", ""]
        lines += [f"- `{k}`: {v.splitlines()[0] if v else ''}" for k, v in result["failed"].items()]
        lines.append("")
    if exp.name == "system1":
        lines += _system1_report(exp, result)
    elif exp.name == "strain":
        lines += _strain_report(exp, result)
    elif exp.name == "stress-vs-resistivity":
        lines += _stress_report(exp, result)
    else:
        lines += _models_report(exp, result)
    path = folder / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def command_line(exp):
    return exp.command or f"run_experiment({exp!r})"


def _settings(exp, result):
    if not result["cases"]:
        return ["Settings: no finished runs.", ""]
    fractions = ", ".join(f"{c['case'].fraction:.2f}" for c in result["cases"])
    text = result["cases"][0]["case"].describe().split(", ", 1)[1]
    return [f"Settings: area fraction {fractions}; {text}; seeds "
            f"{', '.join(map(str, exp.seeds))}.", ""]


def _strain_report(exp, result):
    label = next(iter(result["models"]))
    cases = result["cases"]
    if not cases:
        return ["No finished runs."]
    _save(strain_figure(cases, label), exp.folder / "strain.png")
    out = _settings(exp, result) + ["![1/k̄ and ρ̄ against time](strain.png)", "",
                                    "Tables: " + ", ".join(f"`ensemble_f{c['case'].fraction:.2f}"
                                                           ".csv`" for c in cases) +
                                    " (time s, strain, kbar, inverse_kbar, rhobar (g·Å)⁻¹, "
                                    "log10_rhobar, sigmabar g·Å, stress MPa, each with _sem); "
                                    "every analysed column in `full/`.", "",
                                    MEASURES, ""] + _quick_note(exp) + [
                                    "## Phenomena", "",
                                    _phenomena_table(cases, label, float(exp.steps[1])), ""]
    slope = result["growth"].get(label)
    if slope is not None:
        out += [f"4. Growth of the secondary peak of ρ̄ with density: d(peak)/d(fraction) = "
                f"{_pm(*slope)} per unit area fraction (weighted least squares over the "
                "densities).", ""]
    return out + [DEFINITIONS, ""]


def _stress_report(exp, result):
    label = next(iter(result["models"]))
    if not result["cases"]:
        return ["No finished runs."]
    case = result["cases"][0]
    s = case["summaries"][label]
    phases = Phases.from_steps(exp.steps)
    fits = {"stress": prony_fits(s["time"], s["stress"], phases),
            "rhobar": prony_fits(s["time"], s["rhobar"], phases)}
    _save(stress_figure(case, label, phases, fits), exp.folder / "stress_vs_resistivity.png")
    rows = ["| quantity | terms | hold | αᵢ | τᵢ (s) | rms |", "|---|---|---|---|---|---|"]
    for key, name in (("stress", "Σ|σ_b| (MPa)"), ("rhobar", "ρ̄")):
        for n, f in fits[key].items():
            if f is None:
                rows.append(f"| {name} | {n} | – | fit failed | | |")
                continue
            for seg in range(len(f.segments)):
                al = ", ".join(_pm(a, e) for a, e in zip(f.alpha[seg], f.alpha_err[seg]))
                ta = ", ".join(_pm(a, e) for a, e in zip(f.tau[seg], f.tau_err[seg]))
                rows.append(f"| {name} | {n} | {seg + 1} | {al} | {ta} | {_fmt(f.rms)} |")
    p = case["phenomena"][label][0]
    return _settings(exp, result) + [
        "![stress and ρ̄ against time](stress_vs_resistivity.png)", "",
        "## Prony fits over the holds (ensemble mean; αᵢ = Gᵢ/G₀, shared τᵢ)", "",
        "\n".join(rows), "",
        f"One-term relaxation times: ρ̄ {_tau(p.tau, float(exp.steps[1]))}, stress "
        f"{_tau(p.tau_stress, float(exp.steps[1]))} (errors: bootstrap over seeds unless "
        "marked).",
        "", f"Table: `ensemble_f{case['case'].fraction:.2f}.csv`.", ""]


def _models_report(exp, result):
    if not result["cases"]:
        return ["No finished runs."]
    case = result["cases"][0]
    _save(models_figure(case, result["models"]), exp.folder / "conduction_models.png")
    rows = ["| model | rise of ρ̄ (peak in the ramp) | ρ̄(ramp end)/ρ̄(0) | decay in hold 1 | "
            "τ ρ̄ (s) | secondary peak |", "|---|---|---|---|---|---|"]
    for label in result["models"]:
        p = case["phenomena"][label][0]
        rows.append(f"| {label} | {_change(p.rise, True)} | {_change(p.ramp_end)} | "
                    f"{_pm(p.decay.value, p.decay.error)} | {_tau(p.tau, float(exp.steps[1]))} | "
                    f"{_pm(p.peak.value, p.peak.error)} |")
    return _settings(exp, result) + [
        "![ρ̄ and 1/k̄ relative to the start, per model](conduction_models.png)", "",
        MEASURES.replace("below the tunnelling threshold (3 nm here)",
                         "below each model's threshold (Simmons: the conductance of the "
                         "Simmons formula)"), "", *_quick_note(exp),
        "## Phenomena per conduction model", "", "\n".join(rows), "", DEFINITIONS, ""]


def _system1_report(exp, result):
    if not result["tables"]:
        return ["No finished runs."]
    f2, f3 = system1_figures(result)
    _save(f2, exp.folder / "system1_structure.png")
    _save(f3, exp.folder / "system1_gtol.png")
    gt, k, r = _system1_columns(result)
    seeds = sorted(result["tables"])
    rows = ["| state | gtol (eV/Å) | k̄ (mean ± SEM) | ρ̄ geometric mean | ρ̄/ρ̄(start) | "
            "‖g‖ (max) | iterations (mean) | E (eV, mean) |",
            "|---|---|---|---|---|---|---|---|"]
    n = len(gt)
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.log10(r)
        for j in range(n):
            st = [result["stages"][s][j - 1] for s in seeds] if j else None
            gm = 10 ** np.nanmean(lr[:, j])
            ratio = 10 ** np.nanmean(lr[:, j] - lr[:, 0])
            sem = np.std(k[:, j], ddof=1) / np.sqrt(len(seeds)) if len(seeds) > 1 else np.nan
            if j == 0:
                name, g = "start", "–"
            elif j == n - 1:
                ok = sum(x.get("verified", False) for x in st)
                name, g = f"verified minimum ({ok}/{len(st)})", "–"
            else:
                miss = sum(x.get("status") == "not reached" for x in st)
                name = "first below gtol" + (f" ({miss} not reached)" if miss else "")
                g = _fmt(gt[j])
            rows.append(
                f"| {name} | {g} | {_pm(np.mean(k[:, j]), sem)} | {_fmt(gm)} | {_fmt(ratio)} | "
                + ("–" if j == 0 else _fmt(max(x['gradient_norm'] for x in st))) + " | "
                + ("–" if j == 0 else f"{np.mean([x['nit'] for x in st]):.0f}") + " | "
                + ("–" if j == 0 else f"{np.mean([x['energy'] for x in st]):.1f}") + " |")
    fall = 10 ** np.nanmean(lr[:, 0] - lr[:, -1])
    at_paper = [j for j in range(1, n - 1) if np.isclose(gt[j], 1e-3)]
    paper = ""
    if at_paper:
        j = at_paper[0]
        paper = (f" At the paper's gtol read as 0.01 eV/nm (1e-3 eV/Å) the first state below it "
                 f"is off the minimum by Δk̄ = {np.mean(k[:, j] - k[:, -1]):+.2f} and "
                 f"{np.nanmean(lr[:, j] - lr[:, -1]):+.2f} decades of ρ̄.")
    return [f"System 1: 25 aggregates of 15 and 25 of 5 particles (R = 50 nm) in a 3900 nm "
            f"periodic square, seeds {', '.join(map(str, seeds))}; one minimisation each "
            f"(`minimise` defaults: Newton to a verified minimum, ≤ {exp.system1_maxiter} "
            "iterations); the states where ‖g‖ first fell below each gtol (what a gradient stop "
            "there returns) are the checkpoints; threshold 3 nm.", "",
            "![structure before and after](system1_structure.png)", "",
            "![k̄ and ρ̄ against gtol, down to the minimum](system1_gtol.png)", "",
            "\n".join(rows), "",
            f"ρ̄ falls by a factor {fall:.3g} (geometric mean over seeds) from the random start "
            f"to the verified minimum.{paper}", ""]
