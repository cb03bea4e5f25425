"""A recorded trial's samples packed into a few arrays, decoded one sample at a time.

A 10-minute trial is 60,000 samples: as :class:`~app.study.samples.Sample` objects that is
millions of Python objects, and building them in the server (or unpickling them there) holds
the GIL, and so the control thread, for seconds, with the garbage collector scanning them over
and over. Packed, the numbers are one float64 array and the text columns a list each: it
pickles as a few buffers (cheap to send back from a worker process), and the replay decodes
only the sample it shows.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from app.study.samples import SCHEMA, Sample

_COLUMNS = SCHEMA.db_columns()
NUMBERS = tuple(c.name for c in _COLUMNS if c.sql in ("float", "int", "bool"))
TEXTS = tuple(c.name for c in _COLUMNS if c.sql not in ("float", "int", "bool"))
_SQL = {c.name: c.sql for c in _COLUMNS}
_T = NUMBERS.index("t")


def _number(x: object) -> float:
    return math.nan if x is None else float(x)  # type: ignore[arg-type]


def _decode(name: str, x: float) -> object:
    sql = _SQL[name]
    if sql == "float":
        return x
    if math.isnan(x):
        return None
    return bool(x) if sql == "bool" else int(x)


class PackedSamples(Sequence[Sample]):
    """The samples of one trial, in order, from database rows (``SCHEMA``'s columns)."""

    def __init__(self, rows: Iterable[Mapping[Any, Any]]) -> None:
        numbers: list[list[float]] = []
        self._texts: dict[str, list[str]] = {k: [] for k in TEXTS}
        for r in rows:
            numbers.append([_number(r[k]) for k in NUMBERS])
            for k in TEXTS:
                self._texts[k].append(str(r[k]))
        shape = (len(numbers), len(NUMBERS))
        self._numbers: NDArray[np.float64] = np.array(numbers, dtype=np.float64).reshape(shape)

    def __len__(self) -> int:
        return int(self._numbers.shape[0])

    @overload
    def __getitem__(self, i: int) -> Sample: ...

    @overload
    def __getitem__(self, i: slice) -> list[Sample]: ...

    def __getitem__(self, i: int | slice) -> Sample | list[Sample]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(i)
        i %= n
        row: dict[str, object] = {
            k: _decode(k, x) for k, x in zip(NUMBERS, self._numbers[i].tolist(), strict=True)
        }
        row.update({k: v[i] for k, v in self._texts.items()})
        return SCHEMA.from_db(row)

    def __iter__(self) -> Iterator[Sample]:
        return (self[i] for i in range(len(self)))

    @property
    def times(self) -> list[float]:
        """Every sample's ``t``, without decoding the samples."""
        values: list[float] = self._numbers[:, _T].tolist()
        return values


def sample_times(samples: Sequence[Sample]) -> list[float]:
    """The samples' times: from the packed column when they are packed."""
    if isinstance(samples, PackedSamples):
        return samples.times
    return [s.t for s in samples]
