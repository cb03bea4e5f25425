"""A finished study: its analysis, its output folder, and reading folders back for the console.

``analyse`` turns the run records into the runs table, the ANOVA or the paired comparison, the
recommendation and the paper's findings; ``write`` puts them in a folder (``runs.csv``,
``anova.csv`` or ``summary.csv`` and ``tests.csv``, ``result.json``, ``report.md`` and the PNG
plots), each file written to a temporary name and moved into place, so an interrupted write never
leaves half a file. ``list_studies``/``load_report``/``plot_path`` read such folders back.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from app.control.paradigms import blended
from app.episode.sample_schema import CSV_DIGITS
from app.experiments import anova, findings, sweep
from app.experiments.folder import StudyFolder
from app.experiments.numbers import num, p_value
from app.experiments.spec import StudySpec
from app.lab import plots

LABELS = {
    "execution_time_s": "T [s]",
    "trajectory_length_m": "L [m]",
    "assistance_mean_n": "H [N]",
    "precision_m": "P [m]",
    "placement_error_mean_mm": "placement error [mm]",
    "port_generated_j": "work of the law on the hand [J]",
    "port_dissipated_j": "dissipated by the controller [J]",
    "port_energy_j": "port energy after the controller [J]",
    "port_peak_force_n": "peak device force [N]",
}
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
OBJECTIVE = {"execution_time_s": -1, "trajectory_length_m": -1, "assistance_mean_n": +1}


@dataclass
class StudyResult:
    spec: StudySpec
    frame: pd.DataFrame
    anova: list[anova.Term] = field(default_factory=list)
    recommendation: dict[str, Any] = field(default_factory=dict)
    summary: pd.DataFrame | None = None
    findings: list[dict[str, Any]] = field(default_factory=list)
    sweep: dict[str, Any] | None = None  # analysis = "sweep": app.experiments.sweep.analyse
    # H drawn per operator and guided paradigm (the paper's studies): findings.assistance_drawn
    assistance: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The object ``--json`` prints."""
        out: dict[str, Any] = {
            "study": self.spec.name,
            "n_runs": len(self.frame),
            "runs": _records(self.frame),
            "anova": [
                {
                    k: _clean(v)
                    for k, v in t.to_dict().items()
                    if k in ("metric", "term", "F", "p", "effect")
                }
                for t in self.anova
            ],
            "recommendation": self.recommendation,
            "findings": self.findings,
        }
        if self.summary is not None:
            out["summary"] = _records(self.summary)
        if self.sweep is not None:
            out["sweep"] = self.sweep
        if self.assistance:
            out["assistance"] = {
                "drawn": self.assistance,
                "paper_effects_n": findings.PAPER_H_EFFECTS,
            }
        return out


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item") and not isinstance(v, str | bytes):
        return _clean(v.item())
    return v


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [{str(k): _clean(v) for k, v in row.items()} for row in frame.to_dict("records")]


def runs_frame(spec: StudySpec, records: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """One row per run: the plots' columns plus rep, cell and one column per factor (by name)."""
    names = {f.path: f.name for f in spec.factors}
    summaries = []
    for rec in records:
        run = rec["run"]
        extra = {"index": run["index"], "cell": run["cell"], "rep": run["rep"], "trial": run["rep"]}
        extra.update({names[p]: v for p, v in run["levels"]})
        # a condition by its alpha and guidance (a record cached before they were told apart
        # says "blended")
        extra["paradigm"] = blended(list(run["alpha"]), run["guidance"]).label
        port = rec["summary"].get("port") or {}  # a device port's figures, flat
        extra.update({f"port_{k}": v for k, v in port.items()})
        summaries.append({**rec["summary"], **extra})
    return plots.metrics_frame(summaries)


def recommend(spec: StudySpec, terms: Sequence[anova.Term], frame: pd.DataFrame) -> dict[str, Any]:
    """The paper's objective (shorter T and L, more H) applied to the significant main effects.

    Each significant main effect votes for the level that moves its metric the wanted way,
    weighted by the effect in units of that metric's standard deviation; a factor with no
    significant effect on T, L or H is "free" (the paper's word for Delta).
    """
    out: dict[str, Any] = {}
    for f in spec.factors:
        score, basis = 0.0, []
        for t in terms:
            if t.term != f.name or t.metric not in OBJECTIVE or not t.p < spec.alpha_level:
                continue
            sd = float(pd.to_numeric(frame[t.metric], errors="coerce").std())
            w = OBJECTIVE[t.metric] * t.effect / sd if sd > 0 else 0.0
            score += w
            basis.append({"metric": t.metric, "effect": _clean(t.effect), "p": _clean(t.p)})
        level = "free" if not basis else ("high" if score > 0 else "low")
        value = None if level == "free" else f.levels[1 if level == "high" else 0]
        out[f.name] = {"level": level, "value": value, "label": f.label, "basis": basis}
    return out


def summary_table(frame: pd.DataFrame, metrics: Sequence[str]) -> pd.DataFrame:
    """Mean, median and IQR per paradigm and operator, paradigms in the paper's order."""
    rows = []
    order = plots._paradigms(frame)
    for p in order:
        for op in plots._operators(frame):
            sel = frame[(frame["paradigm"] == p) & (frame["operator"] == op)]
            if sel.empty:
                continue
            row: dict[str, Any] = {"paradigm": p, "operator": op, "n": len(sel)}
            row["completed"] = int(sel["completed"].sum())
            for m in metrics:
                v = pd.to_numeric(sel[m], errors="coerce").dropna()
                q1, q3 = (v.quantile(0.25), v.quantile(0.75)) if len(v) else (math.nan, math.nan)
                row[f"{m}_mean"] = float(v.mean()) if len(v) else math.nan
                row[f"{m}_median"] = float(v.median()) if len(v) else math.nan
                row[f"{m}_iqr"] = float(q3 - q1)
            rows.append(row)
    return pd.DataFrame(rows)


def analyse(spec: StudySpec, records: Sequence[dict[str, Any]]) -> StudyResult:
    """Everything a study reports, computed from its run records."""
    frame = runs_frame(spec, records)
    result = StudyResult(spec, frame)
    if spec.analysis == "anova":
        names = [f.name for f in spec.factors]
        lows = {f.name: f.levels[0] for f in spec.factors}
        result.anova = anova.table(frame, metrics=spec.metrics, factors=names, lows=lows)
        result.recommendation = recommend(spec, result.anova, frame)
        if spec.claims == "paper-tuning":
            result.findings = findings.tuning(result.anova, frame, alpha=spec.alpha_level)
            result.assistance = findings.assistance_drawn(frame)
    elif spec.analysis == "sweep":
        swept, condition = spec.sweep_factors()
        result.sweep = sweep.analyse(
            frame,
            factor=swept.name,
            metrics=spec.metrics,
            baseline=spec.baseline,
            alpha=spec.alpha_level,
            condition=None if condition is None else condition.name,
        )
        result.summary = pd.DataFrame(result.sweep["means"])
    else:
        result.summary = summary_table(frame, spec.metrics)
        if spec.claims == "paper-comparison":
            # a claim naming an operator or paradigm the study lacks is reported untestable
            # (an --operators list without the expert, say), not refuted
            result.findings = findings.comparison(frame, alpha=spec.alpha_level, design_only=True)
            result.assistance = findings.assistance_drawn(frame)
    return result


# --- writing -----------------------------------------------------------------------------------


def plot_files(result: StudyResult) -> dict[str, bytes]:
    """The study's figures by file name."""
    spec, frame = result.spec, result.frame
    out: dict[str, bytes] = {}
    labels = {
        **LABELS,
        **{f.name: f"{f.label} [{f.unit}]" if f.unit else f.label for f in spec.factors},
    }
    if spec.analysis == "anova":
        names = [f.name for f in spec.factors]
        out["main-effects.png"] = plots.main_effects(
            frame, factors=names, metrics=spec.metrics, labels=labels
        )
        if len(names) > 1:
            for m in spec.metrics:
                out[f"interactions-{m}.png"] = plots.interactions(
                    frame, metric=m, factors=names, labels=labels
                )
        return out
    if spec.analysis == "sweep":
        swept, condition = spec.sweep_factors()
        f, c = swept.name, None if condition is None else condition.name
        for m in spec.metrics:
            out[f"{m}-vs-{f}.png"] = sweep.figure(
                frame, factor=f, metric=m, labels=labels, condition=c
            )
        return out
    title = spec.name
    out["placement-error.png"] = plots.render("placement-error", frame, title=title)
    out["execution-time.png"] = plots.render("execution-time", frame, title=title)
    out["error-vs-time.png"] = plots.render("error-vs-time", frame, title=title)
    if set(plots.ASSISTIVE) & set(frame["paradigm"]):
        out["assistance.png"] = plots.render("assistance", frame, title=title)
    return out


def _fmt(v: Any, sig: int = 3) -> str:
    return num(_clean(v), sig)


def _p(v: Any) -> str:
    text = p_value(_clean(v))
    return text if text.startswith("<") else f"= {text}"


def markdown(result: StudyResult, *, plot_names: Sequence[str] = ()) -> str:
    """``report.md``: design, results, findings and figures, ready to paste."""
    spec, frame = result.spec, result.frame
    done = int(frame["completed"].sum()) if len(frame) else 0
    lines = [f"# Study `{spec.name}`", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [
        f"{len(frame)} simulated trials ({done} completed), study seed {spec.seed}, "
        f"{spec.reps} repetition(s) per cell, {spec.seeding} seeding; paradigms "
        f"{', '.join(p.label for p in spec.paradigm_objects())}; "
        f"operators {', '.join(spec.operator_names())}.",
        "",
    ]
    if spec.factors:
        lines += ["## Factors", "", "| factor | parameter | levels |", "|---|---|---|"]
        for f in spec.factors:
            unit = f" {f.unit}" if f.unit else ""
            lines.append(
                f"| {f.label} | `{f.path}` | {' / '.join(f'{v}{unit}' for v in f.levels)} |"
            )
        lines.append("")
    if spec.fixed:
        lines += [
            "Fixed for every run: " + ", ".join(f"`{k}` = {v}" for k, v in spec.fixed.items()),
            "",
        ]
    if result.anova:
        lines += [
            "## ANOVA",
            "",
            "Two-level factorial, main effects and two-way interactions (OLS, type-II sums of "
            "squares). Effect: mean at high minus mean at low; for an interaction, mean where the "
            "two factors are at equal levels minus mean where they differ. "
            f"Significant terms (p < {spec.alpha_level}) are in bold.",
            "",
        ]
        for m in spec.metrics:
            rows = [t for t in result.anova if t.metric == m]
            if not rows:
                continue
            df_r = rows[0].df_resid
            lines += [f"### {LABELS.get(m, m)}", "", f"| term | F(1, {df_r:.0f}) | p | effect |"]
            lines.append("|---|---|---|---|")
            for t in rows:
                b = "**" if t.p < spec.alpha_level else ""
                p = _p(t.p).removeprefix("= ")
                lines.append(f"| {b}{t.term}{b} | {_fmt(t.F)} | {p} | {_fmt(t.effect)} |")
            lines.append("")
    if result.assistance:
        lines += assistance_markdown(result.assistance, tuning=spec.claims == "paper-tuning")
    if result.recommendation:
        lines += [
            "## Recommended setting",
            "",
            "Objective (the paper's): shorter T and L, more H; each factor set by its significant "
            "main effects.",
            "",
            "| factor | level | value |",
            "|---|---|---|",
        ]
        for r in result.recommendation.values():
            lines.append(f"| {r['label']} | {r['level']} | {_fmt(r['value'])} |")
        lines.append("")
    if result.sweep is not None:
        f, cond = spec.sweep_factors()
        labels = {**LABELS, f.name: f.label}
        if cond is not None:
            labels[cond.name] = cond.label
        lines += sweep.markdown(result.sweep, labels=labels, unit=f.unit)
    elif result.summary is not None and len(result.summary):
        s = result.summary
        lines += ["## Summary (mean / median / IQR)", ""]
        metrics = [m for m in spec.metrics if f"{m}_mean" in s.columns]
        lines.append(
            "| paradigm | operator | n | " + " | ".join(LABELS.get(m, m) for m in metrics) + " |"
        )
        lines.append("|---|---|---|" + "---|" * len(metrics))
        for row in s.to_dict("records"):
            cells = [
                f"{_fmt(row[f'{m}_mean'])} / {_fmt(row[f'{m}_median'])} / {_fmt(row[f'{m}_iqr'])}"
                for m in metrics
            ]
            lines.append(
                f"| {row['paradigm']} | {row['operator']} | {row['n']} | "
                + " | ".join(cells)
                + " |"
            )
        lines.append("")
    if result.findings:
        lines += ["## The paper's claims, measured", ""]
        for finding in result.findings:
            lines.append(f"- **{findings.verdict(finding)}**: {finding['claim']}")
            for e in finding["evidence"]:
                lines.append(f"  - {_evidence(e)}")
        lines.append("")
        if spec.claims == "paper-comparison":
            lines += [
                "Tests: one-sided paired t-tests, trials paired by seed (and operator), Holm "
                "correction over all the tests above; Wilcoxon signed-rank p alongside. A claim "
                "that fails is 'not testable with n = ...' where its tests had too few pairs "
                "for any distribution-free test to reach significance after the correction "
                "(n pairs give at best p = 2^-n, every difference the same way).",
                "",
            ]
    if plot_names:
        lines += ["## Figures", ""]
        lines += [f"![{n.removesuffix('.png')}]({n})" for n in plot_names]
        lines.append("")
    return "\n".join(lines)


def paper_effects() -> str:
    """The paper's effects on H in words."""
    return ", ".join(f"{v:.1f} N ({k})" for k, v in findings.PAPER_H_EFFECTS.items())


# what the paper says of the assistance in its comparison: a chart, no figures in the text
PAPER_COMPARISON_H = (
    "The paper gives its comparison's assistance only as a chart (no figures in the text): under "
    "assist-as-needed its experts barely perceived the force, its naive users occasionally "
    "needed more; fixed assistance is always on. Its tuning found effects on H of "
)


def assistance_markdown(drawn: Sequence[dict[str, Any]], *, tuning: bool = True) -> list[str]:
    """The distribution of H per operator and guided paradigm, beside the paper's figures."""
    intro = (
        f"The paper's tuning found effects on H of {paper_effects()}. An operator who draws far "
        "less assistance than that in every cell cannot show those effects, so read the claims "
        "on H and the recommendation beside what the simulated operator drew."
        if tuning
        else f"{PAPER_COMPARISON_H}{paper_effects()}."
    )
    quantiles = [f"{round(100 * q)} %" for q in findings.QUANTILES]
    lines = [
        "## Assistance the operator drew",
        "",
        intro + " H is a run's mean guidance force (its integral over the trial divided by "
        "the trial's time); the quantiles are over runs.",
        "",
        "| operator | paradigm | runs | mean H [N] | sd [N] | min | "
        + " | ".join(quantiles)
        + " | max [N] |",
        "|---|---|---|---|---|---|" + "---|" * len(quantiles) + "---|",
    ]
    for d in drawn:
        cells = [
            num(d[k])
            for k in ("mean_n", "sd_n", "min_n", *map(findings.quantile_key, findings.QUANTILES))
        ]
        cells.append(num(d["max_n"]))
        lines.append(f"| {d['operator']} | {d['paradigm']} | {d['runs']} | {' | '.join(cells)} |")
    return [*lines, ""]


def _evidence(e: dict[str, Any]) -> str:
    if "a" in e:  # paired test
        a = "/".join(e["a"].values())
        b = "/".join(e["b"].values())
        return (
            f"{LABELS.get(e['metric'], e['metric'])}: {a} − {b} = {_fmt(e['mean_diff'])} "
            f"(n = {e['n']}, p {_p(e['p'])}, Holm p {_p(e['p_holm'])}, "
            f"Wilcoxon p {_p(e['p_wilcoxon'])}"
            + (
                ""
                if e.get("testable", True)
                else f"; not testable: the smallest Holm p {e['n']} pairs allow is "
                f"{num(e.get('smallest_p'))}"
            )
            + ")"
        )
    return (
        f"{LABELS.get(e['metric'], e['metric'])} ~ {e['term']}: effect {_fmt(e.get('effect'))}, "
        f"F = {_fmt(e.get('F'))}, p {_p(e.get('p'))}" + (" ✓" if e["holds"] else " ✗")
    )


def write(result: StudyResult, folder: StudyFolder) -> list[Path]:
    """Write the study's files into its claimed folder (beside the cache the runs came from);
    returns the paths written."""

    def csv(frame: pd.DataFrame) -> bytes:
        """Floats as the console's every CSV writes them, a column of whole numbers (seeds,
        counts) in full."""
        out = frame.copy()
        for c in out.columns:
            v = out[c].dropna() if out[c].dtype.kind == "f" else None
            if v is not None and len(v) and bool(((v == v.round()) & (v.abs() < 2**53)).all()):
                out[c] = out[c].astype("Int64")
        return out.to_csv(index=False, float_format=f"%.{CSV_DIGITS}g").encode()

    files: dict[str, bytes] = {"runs.csv": csv(result.frame)}
    if result.anova:
        files["anova.csv"] = csv(pd.DataFrame([t.to_dict() for t in result.anova]))
    if result.summary is not None:
        files["summary.csv"] = csv(result.summary)
    tests = [dict(e, claim=f["claim"]) for f in result.findings for e in f["evidence"] if "a" in e]
    if tests:
        files["tests.csv"] = csv(pd.json_normalize(tests))
    pngs = plot_files(result)
    files.update(pngs)
    files["result.json"] = json.dumps(result.to_json(), indent=1).encode()
    files["report.md"] = markdown(result, plot_names=list(pngs)).encode()
    meta = {"name": result.spec.name, "finished": datetime.now(UTC).isoformat(timespec="seconds")}
    files["study.json"] = json.dumps({**meta, "spec": result.spec.model_dump()}, indent=1).encode()
    return folder.write(files)


# --- reading back (the console) ----------------------------------------------------------------


def default_dir() -> Path:
    """Where studies go unless told otherwise: ``$SGM_STUDIES_DIR`` or ``var/studies``."""
    return Path(os.environ.get("SGM_STUDIES_DIR", "var/studies"))


@dataclass(frozen=True, slots=True)
class StudyInfo:
    name: str
    finished: str | None
    plots: list[str]
    has_report: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "finished": self.finished,
            "plots": self.plots,
            "has_report": self.has_report,
        }


def _folder(root: Path, name: str) -> Path:
    if not NAME.match(name) or name in (".", ".."):
        raise FileNotFoundError(f"no study named {name!r}")
    path = root / name
    if not path.is_dir():
        raise FileNotFoundError(f"no study named {name!r} in {root}")
    return path


def list_studies(root: Path) -> list[StudyInfo]:
    """Study folders under ``root`` (those with a report, and power studies, whose result is
    their plot and JSON), newest first."""
    out: list[StudyInfo] = []
    if not root.is_dir():
        return out
    for d in root.iterdir():
        report, power = d / "report.md", d / "power.json"
        if not d.is_dir() or not NAME.match(d.name) or not (report.exists() or power.exists()):
            continue
        finished = None
        with contextlib.suppress(OSError, ValueError):
            finished = json.loads((d / "study.json").read_text()).get("finished")
        if finished is None and power.exists():  # a power study: when its result was written
            finished = datetime.fromtimestamp(power.stat().st_mtime, UTC).isoformat()
        pngs = sorted(p.stem for p in d.glob("*.png"))
        out.append(StudyInfo(d.name, finished, pngs, report.exists()))
    return sorted(out, key=lambda s: (s.finished or "", s.name), reverse=True)


def load_report(root: Path, name: str) -> str:
    """The study's ``report.md``; FileNotFoundError if there is none."""
    return (_folder(root, name) / "report.md").read_text()


def plot_path(root: Path, name: str, plot: str) -> Path:
    """The file of one of the study's plots (by stem, e.g. ``execution-time``)."""
    if not NAME.match(plot):
        raise FileNotFoundError(f"no plot named {plot!r}")
    path = _folder(root, name) / f"{plot}.png"
    if not path.is_file():
        raise FileNotFoundError(f"study {name!r} has no plot {plot!r}")
    return path
