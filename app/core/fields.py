"""Request field types shared by the API's bodies: strict numbers that fit what stores them.

Strict: ``"5"`` and ``true`` are not numbers (pydantic's lax mode takes both). Bounded: an id
or a seed that SQLite cannot hold (beyond 64 bits) is a 422 naming the field, not a 500.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, Strict

INT64_MAX = (1 << 63) - 1
# the largest integer a browser's JSON.parse keeps exact; times 1000 plus a trial's index
# (a session's trial seeds) it still fits 64 bits
SEED_MAX = (1 << 53) - 1

Real = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Count = Annotated[int, Strict()]
Id = Annotated[int, Strict(), Field(ge=1, le=INT64_MAX)]
Seed = Annotated[int, Strict(), Field(ge=0, le=SEED_MAX)]
StrictVec3 = tuple[Real, Real, Real]
