"""Session exports: one CSV per trial, a summary CSV of the metrics and the responses, zipped.

Pure functions over plain data (the routes load it from the database), so the same files come
out whatever the storage.
"""

from __future__ import annotations

import csv
import io
import json
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from app.study.samples import Sample, to_csv

SUMMARY_COLUMNS = (
    "session_id",
    "participant",
    "expertise",
    "trial_id",
    "index",
    "paradigm",
    "repetition",
    "status",
    "samples",
    "completed",
    "execution_time_s",
    "placement_error_mean_mm",
    "trajectory_length_m",
    "assistance_mean_n",
    "precision_m",
)


@dataclass(frozen=True, slots=True)
class TrialExport:
    trial_id: int
    index: int
    paradigm: str
    repetition: int
    status: str
    n_items: int
    metrics: Mapping[str, object] | None
    samples: Sequence[Sample] = field(repr=False)

    @property
    def filename(self) -> str:
        return f"trials/trial_{self.index + 1:02d}_{self.paradigm}_{self.trial_id}.csv"


def summary_rows(
    session: Mapping[str, object], trials: Sequence[TrialExport]
) -> list[dict[str, object]]:
    """One row per trial: who, which paradigm, status and the paper's metrics."""
    n_items = max((t.n_items for t in trials), default=0)
    rows: list[dict[str, object]] = []
    for t in trials:
        m = dict(t.metrics or {})
        r: dict[str, object] = {
            "session_id": session["id"],
            "participant": session.get("participant", ""),
            "expertise": session.get("expertise", ""),
            "trial_id": t.trial_id,
            "index": t.index,
            "paradigm": t.paradigm,
            "repetition": t.repetition,
            "status": t.status,
            "samples": len(t.samples),
        }
        for k in SUMMARY_COLUMNS[9:]:
            r[k] = m.get(k, "")
        errors = m.get("placement_error_mm") or []
        for i in range(n_items):
            e = errors[i] if isinstance(errors, list) and i < len(errors) else None
            r[f"placement_error_item{i + 1}_mm"] = "" if e is None else e
        rows.append(r)
    return rows


def _csv(rows: Sequence[Mapping[str, object]], header: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(header), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def responses_csv(responses: Sequence[Mapping[str, object]]) -> str:
    """Long format, one row per answer: paradigm, questionnaire, item, value, the instrument's
    version and when it was answered (consent's text version and time among them)."""
    rows = []
    for r in responses:
        answers = r["answers"]
        assert isinstance(answers, Mapping)
        for item, value in answers.items():
            rows.append(
                {
                    "response_id": r["id"],
                    "paradigm": r["paradigm"],
                    "questionnaire": r["questionnaire"],
                    "item": item,
                    "value": value,
                    "version": r.get("version"),
                    "created_at": r.get("created_at"),
                }
            )
    header = ("response_id", "paradigm", "questionnaire", "item", "value", "version", "created_at")
    return _csv(rows, header)


def scores_csv(responses: Sequence[Mapping[str, object]]) -> str:
    """Long format, one row per score of a response (docs/studies-api.md: how each is scored)."""
    rows = []
    for r in responses:
        scores = r.get("scores") or {}
        assert isinstance(scores, Mapping)
        for name, value in scores.items():
            rows.append(
                {
                    "response_id": r["id"],
                    "paradigm": r["paradigm"],
                    "questionnaire": r["questionnaire"],
                    "score": name,
                    "value": value,
                }
            )
    return _csv(rows, ("response_id", "paradigm", "questionnaire", "score", "value"))


def session_zip(
    session: Mapping[str, object],
    trials: Sequence[TrialExport],
    responses: Sequence[Mapping[str, object]],
    *,
    notes: Sequence[str] = (),
) -> bytes:
    """One session as a zip: session.json, summary.csv, responses.csv/.json, trials/*.csv,
    and NOTES.txt when ``notes`` says what had to be escaped or skipped to export it."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("session.json", json.dumps(session, indent=2, default=str))
        rows = summary_rows(session, trials)
        header = list(SUMMARY_COLUMNS) + [
            k for k in (rows[0] if rows else {}) if k.startswith("placement_error_item")
        ]
        z.writestr("summary.csv", _csv(rows, header))
        z.writestr("responses.csv", responses_csv(responses))
        z.writestr("scores.csv", scores_csv(responses))
        z.writestr("responses.json", json.dumps(list(responses), indent=2, default=str))
        if notes:
            z.writestr("NOTES.txt", "".join(f"{n}\n" for n in notes))
        for t in trials:
            if t.samples:
                z.writestr(t.filename, to_csv(t.samples, t.n_items))
    return buf.getvalue()
