"""The console's figures of one session or of the whole study, as PNG bytes.

The data comes from the service (trial summaries, questionnaire responses), the drawing from
:mod:`app.study.plots`, imported on first use so that matplotlib does not slow the start-up.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd

from app.study.errors import Invalid, NotFound
from app.study.schemas import ResponseOut

if TYPE_CHECKING:
    from app.study.service import StudyService


def ratings_frame(responses: Sequence[ResponseOut]) -> pd.DataFrame:
    """Numeric answers in long form: paradigm, questionnaire, item, value."""
    rows = [
        {"paradigm": r.paradigm, "questionnaire": r.questionnaire, "item": k, "value": v}
        for r in responses
        for k, v in r.answers.items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    ]
    return pd.DataFrame(rows, columns=["paradigm", "questionnaire", "item", "value"])


def render_figure(study: StudyService, kind: str, session_id: int | None) -> bytes:
    """``kind`` (a key of ``plots.KINDS``) over one session, or over every one if None."""
    from app.study import plots

    if kind not in plots.KINDS:
        raise NotFound(f"unknown plot kind {kind!r}; choose one of {', '.join(plots.KINDS)}")
    if kind == "ratings":
        frame = ratings_frame(study.list_responses(session_id))
    else:
        frame = plots.metrics_frame(study.summaries(session_id))
    title = f"session {session_id}" if session_id is not None else "study"
    try:
        return plots.render(kind, frame, title=title)
    except ValueError as exc:
        raise Invalid(str(exc).splitlines()[0]) from None
