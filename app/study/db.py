"""Study storage: the engine, the session factory and the ORM models.

SQLite is the default (one file, WAL mode so the recorder's writes never block the API's reads);
any other SQLAlchemy URL works, PostgreSQL through ``postgresql+psycopg://``. Samples are stored
one row per control tick with plain float columns, so a trial is one indexed range scan; the
per-item positions go to a small JSON text column because the number of items depends on the
scene.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    Boolean,
    Engine,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    create_engine,
    delete,
    event,
    insert,
    select,
    update,
)
from sqlalchemy.orm import (
    DeclarativeBase,
    Mapped,
    Session,
    mapped_column,
    relationship,
    sessionmaker,
)
from sqlalchemy.pool import StaticPool

from app.study.samples import Sample

TRIAL_STATUSES = ("pending", "running", "completed", "stopped", "aborted", "interrupted")
ENDED = ("completed", "stopped", "aborted", "interrupted")


def now() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class Participant(Base):
    __tablename__ = "participants"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    expertise: Mapped[str] = mapped_column(String(16))
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=now)

    sessions: Mapped[list[StudySession]] = relationship(back_populates="participant")


class StudySession(Base):
    __tablename__ = "sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_id: Mapped[int] = mapped_column(ForeignKey("participants.id"), index=True)
    paradigms: Mapped[str] = mapped_column(Text)  # JSON list of slugs
    trials_per_paradigm: Mapped[int] = mapped_column(Integer)
    order: Mapped[str] = mapped_column(String(16))
    seed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    ordinal: Mapped[int] = mapped_column(Integer, default=0)  # Latin-square row
    created_at: Mapped[datetime] = mapped_column(default=now)

    participant: Mapped[Participant] = relationship(back_populates="sessions")
    trials: Mapped[list[Trial]] = relationship(
        back_populates="session", order_by="Trial.index", cascade="all, delete-orphan"
    )


class Trial(Base):
    __tablename__ = "trials"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    paradigm: Mapped[str] = mapped_column(String(64))
    repetition: Mapped[int] = mapped_column(Integer, default=0)
    status: Mapped[str] = mapped_column(String(16), default="pending", index=True)
    seed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    scene: Mapped[str | None] = mapped_column(Text, nullable=True)  # Scene JSON at start
    n_items: Mapped[int] = mapped_column(Integer, default=0)
    started_at: Mapped[datetime | None] = mapped_column(nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(nullable=True)
    metrics: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON, cached at the end

    session: Mapped[StudySession] = relationship(back_populates="trials")


_V3 = ("tip", "tip_true", "desired", "command", "device", "force", "goal", "alpha")


class SampleRow(Base):
    __tablename__ = "samples"

    trial_id: Mapped[int] = mapped_column(ForeignKey("trials.id"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    t: Mapped[float] = mapped_column(Float)
    tip_x: Mapped[float | None] = mapped_column(Float)
    tip_y: Mapped[float | None] = mapped_column(Float)
    tip_z: Mapped[float | None] = mapped_column(Float)
    tip_true_x: Mapped[float | None] = mapped_column(Float)
    tip_true_y: Mapped[float | None] = mapped_column(Float)
    tip_true_z: Mapped[float | None] = mapped_column(Float)
    desired_x: Mapped[float | None] = mapped_column(Float)
    desired_y: Mapped[float | None] = mapped_column(Float)
    desired_z: Mapped[float | None] = mapped_column(Float)
    command_x: Mapped[float | None] = mapped_column(Float)
    command_y: Mapped[float | None] = mapped_column(Float)
    command_z: Mapped[float | None] = mapped_column(Float)
    device_x: Mapped[float | None] = mapped_column(Float)
    device_y: Mapped[float | None] = mapped_column(Float)
    device_z: Mapped[float | None] = mapped_column(Float)
    force_x: Mapped[float | None] = mapped_column(Float)
    force_y: Mapped[float | None] = mapped_column(Float)
    force_z: Mapped[float | None] = mapped_column(Float)
    goal_x: Mapped[float | None] = mapped_column(Float)
    goal_y: Mapped[float | None] = mapped_column(Float)
    goal_z: Mapped[float | None] = mapped_column(Float)
    phase: Mapped[str] = mapped_column(String(32))
    item: Mapped[int] = mapped_column(Integer)
    gripper: Mapped[bool] = mapped_column(Boolean)
    grasped: Mapped[bool] = mapped_column(Boolean)
    holding: Mapped[int | None] = mapped_column(Integer, nullable=True)
    items: Mapped[str] = mapped_column(Text)  # JSON [[x, y, z, status], ...]
    paradigm: Mapped[str] = mapped_column(String(64))
    alpha_x: Mapped[float | None] = mapped_column(Float)
    alpha_y: Mapped[float | None] = mapped_column(Float)
    alpha_z: Mapped[float | None] = mapped_column(Float)
    stiffness: Mapped[float | None] = mapped_column(Float)
    lateness_ms: Mapped[float | None] = mapped_column(Float)


class EventRow(Base):
    __tablename__ = "events"

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int | None] = mapped_column(ForeignKey("trials.id"), index=True, nullable=True)
    at: Mapped[datetime] = mapped_column(default=now)
    kind: Mapped[str] = mapped_column(String(32))
    data: Mapped[str] = mapped_column(Text, default="{}")


class Response(Base):
    __tablename__ = "responses"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("sessions.id"), index=True)
    paradigm: Mapped[str] = mapped_column(String(64))
    questionnaire: Mapped[str] = mapped_column(String(64))
    answers: Mapped[str] = mapped_column(Text)  # JSON object
    created_at: Mapped[datetime] = mapped_column(default=now)


# Engine ---------------------------------------------------------------------------------------


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=NORMAL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()


def make_engine(url: str) -> Engine:
    """An engine for ``url`` with the tables created; SQLite files get WAL mode and their folder.

    A plain ``postgresql://`` URL is routed to psycopg 3 (the driver this project installs).
    """
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        url = "postgresql+psycopg://" + url.split("://", 1)[1]
    if url.startswith("sqlite"):
        path = url.split(":///", 1)[1] if ":///" in url else ""
        memory = path in ("", ":memory:")
        if not memory:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        # an in-memory database exists per connection: share one across the threads
        engine = create_engine(
            url,
            connect_args={"check_same_thread": False},
            poolclass=StaticPool if memory else None,
        )
        event.listen(engine, "connect", _sqlite_pragmas)
    else:
        engine = create_engine(url, pool_pre_ping=True)
    Base.metadata.create_all(engine)
    return engine


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


@contextmanager
def transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """One unit of work: committed on success, rolled back on any exception."""
    with factory() as s, s.begin():
        yield s


# Samples --------------------------------------------------------------------------------------


def _num(x: float) -> float | None:
    return None if math.isnan(x) else x  # SQLite stores NaN as NULL anyway; be explicit


def _back(x: float | None) -> float:
    return math.nan if x is None else float(x)


def sample_values(trial_id: int, seq: int, s: Sample) -> dict[str, object]:
    """The row for one sample, as a dict for a bulk ``insert().values([...])``."""
    v: dict[str, object] = {"trial_id": trial_id, "seq": seq, "t": s.t}
    for name in _V3:
        vec = getattr(s, name)
        v[f"{name}_x"], v[f"{name}_y"], v[f"{name}_z"] = (_num(c) for c in vec)
    v.update(
        phase=s.phase,
        item=s.item,
        gripper=s.gripper,
        grasped=s.grasped,
        holding=s.holding,
        items=json.dumps(
            [
                [_num(p[0]), _num(p[1]), _num(p[2]), st]
                for p, st in zip(s.items, s.item_status, strict=True)
            ]
        ),
        paradigm=s.paradigm,
        stiffness=_num(s.stiffness),
        lateness_ms=_num(s.lateness_ms),
    )
    return v


def insert_samples(
    session: Session, rows: Sequence[tuple[int, int, Sample]], *, batch: int = 500
) -> None:
    """Bulk-insert ``(trial_id, seq, sample)`` rows (executemany in batches)."""
    for i in range(0, len(rows), batch):
        chunk = [sample_values(t, q, s) for t, q, s in rows[i : i + batch]]
        session.execute(insert(SampleRow), chunk)


def _v3(r: SampleRow, name: str) -> tuple[float, float, float]:
    return (
        _back(getattr(r, f"{name}_x")),
        _back(getattr(r, f"{name}_y")),
        _back(getattr(r, f"{name}_z")),
    )


def to_sample(r: SampleRow) -> Sample:
    items = json.loads(r.items)
    return Sample(
        t=r.t,
        tip=_v3(r, "tip"),
        tip_true=_v3(r, "tip_true"),
        desired=_v3(r, "desired"),
        command=_v3(r, "command"),
        device=_v3(r, "device"),
        force=_v3(r, "force"),
        goal=_v3(r, "goal"),
        phase=r.phase,
        item=r.item,
        gripper=bool(r.gripper),
        grasped=bool(r.grasped),
        holding=r.holding,
        items=tuple((_back(x), _back(y), _back(z)) for x, y, z, _ in items),
        item_status=tuple(str(st) for *_, st in items),
        paradigm=r.paradigm,
        alpha=_v3(r, "alpha"),
        stiffness=_back(r.stiffness),
        lateness_ms=_back(r.lateness_ms),
    )


def load_samples(session: Session, trial_id: int) -> list[Sample]:
    rows = session.scalars(
        select(SampleRow).where(SampleRow.trial_id == trial_id).order_by(SampleRow.seq)
    )
    return [to_sample(r) for r in rows]


def iter_samples(session: Session, trial_id: int, *, chunk: int = 2000) -> Iterable[Sample]:
    """Samples of a trial streamed in chunks, for exports of long trials."""
    stmt = (
        select(SampleRow)
        .where(SampleRow.trial_id == trial_id)
        .order_by(SampleRow.seq)
        .execution_options(yield_per=chunk)
    )
    for r in session.scalars(stmt):
        yield to_sample(r)


def delete_recording(session: Session, trial_id: int) -> None:
    session.execute(delete(SampleRow).where(SampleRow.trial_id == trial_id))
    session.execute(delete(EventRow).where(EventRow.trial_id == trial_id))


def recover_interrupted(factory: sessionmaker[Session]) -> list[int]:
    """Startup recovery: trials left ``running`` by a dead server become ``interrupted``.

    What they recorded is kept. Returns the ids of the trials changed.
    """
    with transaction(factory) as s:
        ids = list(s.scalars(select(Trial.id).where(Trial.status == "running")))
        if ids:
            s.execute(
                update(Trial)
                .where(Trial.id.in_(ids))
                .values(status="interrupted", ended_at=now(), metrics=None)
            )
    return ids
