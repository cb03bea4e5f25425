"""Session and study exports: one CSV per trial, a summary CSV of the metrics, the responses
and the recorded events, and each trial's camera video with its frame times, zipped (a study
zip holds one folder per session).

Pure functions over plain data (the routes load it from the database), so the same files come
out whatever the storage.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import stat
import time
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from app.episode.sample_schema import csv_float
from app.episode.samples import Sample, to_csv
from app.video.files import SUMMARY, CameraVideo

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
    videos: Sequence[CameraVideo] = ()  # one file per camera (app.video.files)

    @property
    def filename(self) -> str:
        return f"{self.stem}.csv"

    @property
    def stem(self) -> str:
        """The trial's files' names without their ending: ``<stem>.csv``, and per camera
        ``<stem>.<camera>.mp4`` and ``<stem>.<camera>.times.csv``."""
        return f"trials/trial_{self.index + 1:02d}_{self.paradigm}_{self.trial_id}"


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


def _cell(v: object) -> object:
    """A value as the CSVs write it: floats to the samples' precision, None empty."""
    if v is None:
        return ""
    return csv_float(v) if isinstance(v, float) else v


def _csv(rows: Sequence[Mapping[str, object]], header: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(header), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(v) for k, v in r.items()})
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


EVENT_COLUMNS = ("event_id", "trial_id", "at", "kind", "data")


def events_csv(events: Sequence[Mapping[str, object]]) -> str:
    """One row per recorded event (button, watchdog, paradigm, connection, estop, device_link,
    task_done): when (UTC), of which trial, and its data as one JSON object."""
    rows = [
        {
            "event_id": e["id"],
            "trial_id": e["trial_id"],
            "at": e["at"],
            "kind": e["kind"],
            "data": json.dumps(e["data"], sort_keys=True, default=str),
        }
        for e in events
    ]
    return _csv(rows, EVENT_COLUMNS)


@dataclass(frozen=True, slots=True)
class SessionExport:
    """Everything one session's files are made of, loaded from the database."""

    session: Mapping[str, object]
    trials: Sequence[TrialExport]
    responses: Sequence[Mapping[str, object]]
    events: Sequence[Mapping[str, object]] = ()
    notes: Sequence[str] = ()


def _put(z: zipfile.ZipFile, name: str, data: str | bytes) -> None:
    """One file into the zip, readable by everyone once unzipped (mode 0644; ``writestr`` with a
    bare name gives 0600, which hides the files from a lab's shared analysis account)."""
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.compress_type = z.compression
    info.external_attr = (stat.S_IFREG | 0o644) << 16
    z.writestr(info, data)


def _put_file(z: zipfile.ZipFile, name: str, path: Path, *, compress: bool) -> None:
    """A file on disk into the zip in pieces (a trial's video may be larger than memory
    should hold), readable by everyone as :func:`_put`'s; video is stored as it is (it
    compresses no further)."""
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.compress_type = z.compression if compress else zipfile.ZIP_STORED
    info.external_attr = (stat.S_IFREG | 0o644) << 16
    with path.open("rb") as src, z.open(info, "w", force_zip64=True) as dst:
        shutil.copyfileobj(src, dst, 1 << 20)


def write_videos(z: zipfile.ZipFile, t: TrialExport, *, prefix: str = "") -> None:
    """The trial's video: per camera the file and its frame times, and the recording's
    summary (format, frames written and dropped) as ``<stem>.video.json``."""
    for v in t.videos:
        _put_file(z, f"{prefix}{t.stem}.{v.camera}{v.path.suffix}", v.path, compress=False)
        if v.times_path.is_file():
            _put_file(z, f"{prefix}{t.stem}.{v.camera}.times.csv", v.times_path, compress=True)
    if t.videos and (summary := t.videos[0].path.with_name(SUMMARY)).is_file():
        _put_file(z, f"{prefix}{t.stem}.video.json", summary, compress=True)


def write_session(z: zipfile.ZipFile, ex: SessionExport, *, prefix: str = "") -> None:
    """The session's files into ``z`` under ``prefix``: session.json, summary.csv,
    responses.csv/.json, scores.csv, events.csv, trials/*.csv, each trial's video
    (:func:`write_videos`), and NOTES.txt when ``notes`` says what had to be escaped or
    skipped to export it."""
    _put(z, prefix + "session.json", json.dumps(ex.session, indent=2, default=str))
    rows = summary_rows(ex.session, ex.trials)
    header = list(SUMMARY_COLUMNS) + [
        k for k in (rows[0] if rows else {}) if k.startswith("placement_error_item")
    ]
    _put(z, prefix + "summary.csv", _csv(rows, header))
    _put(z, prefix + "responses.csv", responses_csv(ex.responses))
    _put(z, prefix + "scores.csv", scores_csv(ex.responses))
    _put(z, prefix + "responses.json", json.dumps(list(ex.responses), indent=2, default=str))
    _put(z, prefix + "events.csv", events_csv(ex.events))
    if ex.notes:
        _put(z, prefix + "NOTES.txt", "".join(f"{n}\n" for n in ex.notes))
    for t in ex.trials:
        if t.samples:
            _put(z, prefix + t.filename, to_csv(t.samples, t.n_items))
        write_videos(z, t, prefix=prefix)


def session_zip(
    session: Mapping[str, object],
    trials: Sequence[TrialExport],
    responses: Sequence[Mapping[str, object]],
    *,
    events: Sequence[Mapping[str, object]] = (),
    notes: Sequence[str] = (),
) -> bytes:
    """One session as a zip (the files of :func:`write_session`)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        write_session(z, SessionExport(session, trials, responses, events, notes))
    return buf.getvalue()


def write_study_zip(
    out: IO[bytes],
    sessions: Iterable[SessionExport],
    *,
    withdrawals: Sequence[Mapping[str, object]] = (),
) -> int:
    """Every session into one zip written to ``out``: ``session_<id>/`` holds that session's
    files, ``withdrawals.csv`` the withdrawn participant ids and when. ``sessions`` is
    consumed one at a time, so only one session's samples are in memory. Returns how many."""
    n = 0
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for ex in sessions:
            write_session(z, ex, prefix=f"session_{ex.session['id']}/")
            n += 1
        _put(z, "withdrawals.csv", _csv(list(withdrawals), ("participant_id", "withdrawn_at")))
    return n
