"""The Markdown report of an experiment (``<out>/<experiment>/report.md``), with its figures
(drawn by :mod:`ase_vdwcomposite.plotting`)."""
from pathlib import Path

import numpy as np

from .. import units
from ..plotting import (models_figure, save_png, strain_figure, stress_figure, system1_columns,
                        system1_figures)
from .phenomena import Phases, fit_holds


def prony_fits(t, y, phases, terms=(1, 2)):
    """{n: PronyFit or None} over the holds of the ensemble mean ``y``."""
    return {n: fit_holds(t, y, phases, n) for n in terms}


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
    rows = [f"| {cases[0]['case'].fraction_name} | seeds | 1. peak ρ̄ in the ramp / ρ̄(0) | 1. ρ̄(ramp end) / ρ̄(0) | "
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
the resistivity measure (1/(g·Å); ∞ without a network).  **Σ|σ_b|** = the total stress of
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
        lines += _failures(exp, result)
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


def _cell(text):
    """Text as one Markdown table cell (``|`` escaped, one line)."""
    return " ".join(str(text).split()).replace("|", r"\|")


def _attempts(f, retries):
    """How often a failed member ran, and why not more often."""
    n = f["attempts"]
    if n > 1:
        return f"{n} (retried {n - 1} time{'s' if n > 2 else ''})"
    if not f["retryable"]:
        return "1 (not retried: a deterministic error, which a retry repeats)"
    return f"1 (not retried: retries {retries})"


def _where(f, out):
    """Failed at, t (s), strain and frames kept: the cells of a failed member's row (its
    trajectory named relative to the output folder ``out``)."""
    if "frames" not in f:
        return "–", "–", "–", "–"
    if f.get("error_reading"):
        return "?", "–", "–", _cell(f["error_reading"])
    step, n = f.get("step"), f["frames"]
    traj = Path(f["traj"]).absolute()
    if traj.is_relative_to(Path(out).absolute()):
        traj = traj.relative_to(Path(out).absolute())
    kept = "none" if not n else f"{n} (steps 0–{n - 1}) in `{traj}`; a rerun resumes there"
    if step is None:
        return "after the last step", "–", "–", kept
    if step == 0:
        return "the start (build or equilibration)", "0", "0", kept
    return (f"step {step} of {f['nsteps']}", f"{f['time']:g}", f"{f['strain']:g}", kept)


def _failures(exp, result):
    """The failed members as a table: where each stopped, its error, its attempts."""
    failures = result.get("failures") or [
        dict(key=k, what="member", error=v.splitlines()[0] if v else "", attempts=1,
             retryable=False) for k, v in result["failed"].items()]
    rows = ["| member | failed at | t (s) | strain | frames kept | error | attempts |",
            "|---|---|---|---|---|---|---|"]
    for f in failures:
        at, t, strain, kept = _where(f, exp.out)
        # the runner's note of the step is the row's own columns
        notes = [n for n in f.get("notes", []) if "frames" not in f or
                 not n.startswith("at step ")]
        error = f["error"] + "".join(f" ({n})" for n in notes)
        rows.append(f"| `{f['key']}` ({f['what']}) | {at} | {t} | {strain} | {kept} | "
                    f"{_cell(error)} | {_attempts(f, exp.retries)} |")
    return ["**Failed members**, left out of every table and figure below:", "",
            "\n".join(rows), ""]


def _save(result, figure, path):
    """Save ``figure`` to ``path`` and note it among the files written."""
    save_png(figure, path)
    result.setdefault("written", []).append(path)


def command_line(exp):
    return exp.command or f"run_experiment({exp!r})"


def _settings(exp, result):
    if not result["cases"]:
        return ["Settings: no finished runs.", ""]
    fractions = ", ".join(f"{c['case'].fraction:.2f}" for c in result["cases"])
    case = result["cases"][0]["case"]
    text = case.describe().split(", ", 1)[1]
    if case.cutoff == "auto":  # resolved per density
        values = ", ".join(f"{c['case'].cutoff_value() / units.nm:g} nm at "
                           f"{c['case'].fraction:.2f}" for c in result["cases"])
        text = text.replace(case.describe_cutoff(), (
            f"cutoff auto ({case.cutoff_mode}; the smallest whose far-field force bound is ≤ "
            f"{case.far_field_tol:g} eV/Å a particle: {values}; the paper's 800 nm with plain "
            "truncation is `--model paper`, docs/model.md has what the choice costs)"))
    dim = "3D (the paper's mixture in a cube), " if case.dim == 3 else ""
    return [f"Settings: {dim}{case.fraction_name} {fractions}; {text}; seeds "
            f"{', '.join(map(str, exp.seeds))}.", ""]


def _strain_report(exp, result):
    label = next(iter(result["models"]))
    cases = result["cases"]
    if not cases:
        return ["No finished runs."]
    _save(result, strain_figure(cases, label), exp.folder / "strain.png")
    out = _settings(exp, result) + ["![1/k̄ and ρ̄ against time](strain.png)", "",
                                    "Tables: " + ", ".join(f"`ensemble_f{c['case'].fraction:.2f}"
                                                           ".csv`" for c in cases) +
                                    " (time s, strain, kbar, inverse_kbar, rhobar 1/Å, "
                                    "log10_rhobar, sigmabar Å, stress MPa, each with _sem); "
                                    "every analysed column in `full/`.", "",
                                    MEASURES, ""] + _quick_note(exp) + [
                                    "## Phenomena", "",
                                    _phenomena_table(cases, label, float(exp.steps[1])), ""]
    slope = result["growth"].get(label)
    if slope is not None:
        out += [f"4. Growth of the secondary peak of ρ̄ with density: d(peak)/d(fraction) = "
                f"{_pm(*slope)} per unit {cases[0]['case'].fraction_name} (weighted least "
                "squares over the "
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
    _save(result, stress_figure(case, label, phases, fits),
          exp.folder / "stress_vs_resistivity.png")
    rows = ["| quantity | terms | hold | αᵢ | τᵢ (s) | rms |", "|---|---|---|---|---|---|"]
    for key, name in (("stress", r"Σ\|σ_b\| (MPa)"), ("rhobar", "ρ̄")):  # \| in a cell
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
    _save(result, models_figure(case, result["models"]), exp.folder / "conduction_models.png")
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


def _system1_cutoff(exp):
    """"cutoff 390 nm (smooth, auto)" of System 1's model."""
    from ..calculators import CompositeCalculator
    from .paper import SYSTEM1_SIDE, system1_calculator
    from .runs import PAPER_MIXTURE

    calc = CompositeCalculator(**system1_calculator(exp))
    particles = sum(count * size for count, size in PAPER_MIXTURE)
    value = calc.cutoff_at(particles / SYSTEM1_SIDE**2, 2) / units.nm
    auto = ", auto" if calc.parameters["cutoff"] == "auto" else ""
    return f"cutoff {value:g} nm ({calc.parameters['cutoff_mode']}{auto})"


def _system1_report(exp, result):
    if not result["tables"]:
        return ["No finished runs."]
    f2, f3 = system1_figures(result)
    _save(result, f2, exp.folder / "system1_structure.png")
    _save(result, f3, exp.folder / "system1_gtol.png")
    gt, k, r = system1_columns(result)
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
            f"iterations; {_system1_cutoff(exp)}); the states where ‖g‖ first fell below each "
            "gtol (what a gradient stop there returns) are the checkpoints; threshold 3 nm.", "",
            "![structure before and after](system1_structure.png)", "",
            "![k̄ and ρ̄ against gtol, down to the minimum](system1_gtol.png)", "",
            "\n".join(rows), "",
            f"ρ̄ falls by a factor {fall:.3g} (geometric mean over seeds) from the random start "
            f"to the verified minimum.{paper}", ""]
