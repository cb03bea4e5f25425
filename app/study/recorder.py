"""Writes samples and events to the database off the control loop.

The runtime calls :meth:`Recorder.sample` once per tick; that only appends to a deque (O(1), no
lock, no I/O). A background thread drains the deque every ``flush_s`` seconds in one transaction,
so a server killed mid-trial loses at most the samples of the last flush interval, and the
control loop never waits on the disk.
"""

from __future__ import annotations

import itertools
import json
import logging
import threading
from collections import deque
from typing import Any

from sqlalchemy import insert
from sqlalchemy.orm import Session, sessionmaker

from app.study.db import EventRow, insert_samples, transaction
from app.study.samples import Sample

log = logging.getLogger(__name__)
MAX_RETRIES = 20  # a database away for ~5 s is waited for; after that the batch is dropped


class Recorder:
    """Batches samples and events of the trial being recorded into the database."""

    def __init__(self, factory: sessionmaker[Session], *, flush_s: float = 0.25) -> None:
        if not 0 < flush_s <= 1.0:
            raise ValueError("flush_s: must be in (0, 1] s so a crash loses at most a second")
        self._factory = factory
        self._flush_s = flush_s
        self._samples: deque[tuple[int, int, Sample]] = deque()
        self._events: deque[tuple[int | None, int | None, str, str]] = deque()
        # the session of the trial begun last, until it has no trial left to run: events
        # between its trials (a stop raised while the next is set up) are its too
        self._session: int | None = None
        # (trial id, its sequence counter), swapped as one attribute so the control thread
        # never pairs one trial's id with another's counter
        self._cur: tuple[int, itertools.count[int]] | None = None
        self._armed = False  # waiting for the first tick after a reset (t == 0)
        self._paused: int | None = None
        self._failures = 0
        self._stop = threading.Event()
        self._lock = threading.Lock()  # serialises flushes (thread vs. explicit flush())
        self._thread: threading.Thread | None = None
        self.written = 0
        self.errors = 0

    # lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="sgm-recorder", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the thread after writing everything still queued."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.flush()

    @property
    def trial_id(self) -> int | None:
        cur = self._cur
        return None if cur is None else cur[0]

    @property
    def paused_trial(self) -> int | None:
        return self._paused

    def begin(
        self, trial_id: int, *, session_id: int | None = None, from_reset: bool = False
    ) -> None:
        """Record every following sample under ``trial_id``, and the events under it and its
        ``session_id`` (which stays for the events after it, see :meth:`leave_session`).

        With ``from_reset`` samples are skipped until the first one at t = 0, i.e. the first
        tick after the runtime's reset, whichever thread the reset comes from.
        """
        self._session = session_id
        self._paused = None
        self._armed = from_reset
        self._cur = (trial_id, itertools.count())

    def pause(self) -> None:
        """Stop taking samples now (O(1), safe inside the control loop); end() writes them."""
        cur = self._cur
        self._cur = None
        if cur is not None:
            self._paused = cur[0]

    def leave_session(self) -> None:
        """The session has no trial left to run: later events belong to no session."""
        self._session = None

    @property
    def session_id(self) -> int | None:
        return self._session

    def end(self) -> None:
        """Stop recording and write what is queued before returning."""
        self._cur = None
        self._paused = None
        self.flush()

    # sinks (called from the control loop) -----------------------------------------------------
    def sample(self, s: Sample) -> None:
        cur = self._cur
        if cur is None:
            return
        if self._armed:
            if s.t != 0.0:
                return
            self._armed = False
        self._samples.append((cur[0], next(cur[1]), s))

    def event(self, kind: str, data: dict[str, Any]) -> None:
        self._events.append((self.trial_id, self._session, kind, json.dumps(data, default=str)))

    # writing ----------------------------------------------------------------------------------
    def flush(self) -> int:
        """Write everything queued now; returns the number of samples written."""
        with self._lock:
            rows: list[tuple[int, int, Sample]] = []
            while self._samples:
                rows.append(self._samples.popleft())
            events: list[tuple[int | None, int | None, str, str]] = []
            while self._events:
                events.append(self._events.popleft())
            if not rows and not events:
                return 0
            try:
                with transaction(self._factory) as s:
                    insert_samples(s, rows)
                    if events:
                        s.execute(
                            insert(EventRow),
                            [
                                {"trial_id": t, "session_id": sid, "kind": k, "data": d}
                                for t, sid, k, d in events
                            ],
                        )
            except Exception:
                self.errors += 1
                self._failures += 1
                if self._failures >= MAX_RETRIES:
                    log.exception(
                        "recorder: dropping %d samples after repeated failures", len(rows)
                    )
                    self._failures = 0
                    return 0
                # keep the data for the next try rather than dropping it
                self._samples.extendleft(reversed(rows))
                self._events.extendleft(reversed(events))
                log.exception("recorder: write failed, retrying at the next flush")
                return 0
            self._failures = 0
            self.written += len(rows)
            return len(rows)

    def _run(self) -> None:
        while not self._stop.wait(self._flush_s):
            self.flush()
