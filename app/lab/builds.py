"""The heavy reads of the study data, as plain functions a worker process runs.

A 10-minute trial's CSV, MCAP or export builds millions of Python objects; in the server's
process that holds the GIL (the control thread's too) for seconds, whatever thread it runs in.
So each build here takes only picklable arguments (a :class:`Database`, ids, a file path),
opens the database itself read-only, writes its file and returns a small answer: the server
only streams the file. The server that owns the database keeps writing it meanwhile (SQLite's
WAL lets a reader in another process see the last commit).
"""

from __future__ import annotations

import csv
import functools
import os
import weakref
from dataclasses import dataclass

from sqlalchemy import Engine, create_engine, event, select
from sqlalchemy.orm import Session

from app.core.scene import Scene
from app.episode.packed import PackedSamples
from app.episode.samples import SCHEMA
from app.lab.db import SAMPLES, Trial, iter_csv_rows, iter_samples, session_factory, sqlite_file
from app.lab.export import SessionExport, write_session
from app.lab.mcap_export import write_mcap_to
from app.lab.service import StudyService
from app.video.files import trial_videos


@dataclass(frozen=True, slots=True)
class Database:
    """Where a worker finds the study: the server's database URL and questionnaire folders."""

    url: str
    questionnaire_dirs: tuple[str, ...] = ()
    video_dir: str | None = None  # the trials' video (app.video.files): the exports include it

    @property
    def shareable(self) -> bool:
        """Whether another process can open it (an in-memory SQLite lives in one process)."""
        return not self.url.startswith("sqlite") or sqlite_file(self.url) is not None


def _read_only_pragmas(dbapi_conn: object, _record: object) -> None:
    cur = dbapi_conn.cursor()  # type: ignore[attr-defined]
    cur.execute("PRAGMA busy_timeout=5000")
    cur.execute("PRAGMA query_only=ON")
    cur.close()


def read_only_engine(url: str) -> Engine:
    """An engine that cannot write: SQLite opened ``mode=ro``, any other with read-only
    transactions. Nothing is created: the server that owns the database made it."""
    path = sqlite_file(url)
    if path is not None:
        engine = create_engine(
            f"sqlite:///file:{path.resolve()}?mode=ro&uri=true",
            connect_args={"check_same_thread": False},
        )
        event.listen(engine, "connect", _read_only_pragmas)
        return engine
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        url = "postgresql+psycopg://" + url.split("://", 1)[1]
    return create_engine(url, pool_pre_ping=True).execution_options(postgresql_readonly=True)


class _Detached:
    """The runtime of a reader: no loop to hook, the default scene for old trials."""

    def __init__(self) -> None:
        self.sample_sinks: list[object] = []
        self.event_sinks: list[object] = []

    @property
    def scene(self) -> object:
        from app.core.scene import Scene

        return Scene()

    def reset(self, **_: object) -> None:
        raise RuntimeError("a reader of the study cannot reset the robot")


_LOCAL: weakref.WeakValueDictionary[Database, StudyService] = weakref.WeakValueDictionary()


def serve_locally(db: Database, study: StudyService) -> None:
    """In the server's own process, read ``db`` through its service (the thread fallback)."""
    _LOCAL[db] = study


def reader(db: Database) -> StudyService:
    """The study service this process reads ``db`` with: the server's own, or in a worker a
    read-only one, opened once."""
    local = _LOCAL.get(db)
    return local if local is not None else _reader(db)


@functools.cache
def _reader(db: Database) -> StudyService:
    return StudyService(
        session_factory(read_only_engine(db.url)),
        _Detached(),  # type: ignore[arg-type]
        questionnaire_dirs=db.questionnaire_dirs,
        video_dir=db.video_dir,
        read_only=True,
    )


def _trial(s: Session, trial_id: int) -> Trial:
    from app.lab.errors import NotFound

    t = s.get(Trial, trial_id)
    if t is None:
        raise NotFound.for_id("trial", trial_id)
    return t


def trial_csv(db: Database, trial_id: int, path: str) -> int:
    """The trial's samples as CSV into ``path``, streamed from the database; its size."""
    with reader(db).factory() as s:
        n_items = _trial(s, trial_id).n_items
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(SCHEMA.columns(n_items))
            w.writerows(iter_csv_rows(s, trial_id))
    return os.path.getsize(path)


def trial_mcap(db: Database, trial_id: int, path: str) -> int:
    """The trial's samples, scene and video as MCAP into ``path`` (see app.lab.mcap_export);
    its size."""
    with reader(db).factory() as s:
        t = _trial(s, trial_id)
        start_ns = int(t.started_at.timestamp() * 1e9) if t.started_at else 0
        meta = {"trial_id": str(trial_id), "paradigm": t.paradigm, "status": t.status}
        scene = Scene.model_validate_json(t.scene) if t.scene else Scene()
        videos = trial_videos(db.video_dir, trial_id)
        with open(path, "wb") as f:
            write_mcap_to(
                f,
                iter_samples(s, trial_id),
                start_ns=start_ns,
                metadata=meta,
                scene=scene,
                videos=videos,
            )
    return os.path.getsize(path)


def session_zip(db: Database, session_id: int, path: str) -> int:
    """One session's export zip into ``path``; its size."""
    import zipfile

    ex: SessionExport = reader(db)._session_export(session_id)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        write_session(z, ex)
    return os.path.getsize(path)


def study_zip(db: Database, path: str) -> int:
    """The whole study's export zip into ``path`` (one session in memory at a time); its size."""
    with open(path, "wb") as f:
        reader(db).export_study(f)
    return os.path.getsize(path)


def replay_samples(db: Database, trial_id: int, path: str) -> dict[str, list[str]]:
    """A trial's samples for the 3D view's replay, packed into ``path`` (a ``.npy`` the server
    memory-maps, :meth:`PackedSamples.mapped`); returns the text columns' values."""
    with reader(db).factory() as s:
        _trial(s, trial_id)
        q = select(SAMPLES).where(SAMPLES.c.trial_id == trial_id).order_by(SAMPLES.c.seq)
        rows = s.execute(q.execution_options(yield_per=2000))
        return PackedSamples(r._mapping for r in rows).write(path)


def figure(db: Database, kind: str, session_id: int | None) -> bytes:
    """One of the console's figures as PNG bytes (app.lab.figures)."""
    from app.lab.figures import render_figure

    return render_figure(reader(db), kind, session_id)


def ready() -> int:
    """A no-op job: the worker is up (its pid)."""
    return os.getpid()
