"""Names per run of a batch (a phase, a stage, a cube's status), held as small integers.

Apart from :mod:`app.core.num` because it subclasses ``numpy.ndarray``, which mypyc cannot
compile (mypy 2.5 refuses a native class whose base is only known from a stub). The compiled
core never builds one: it runs one trial, where a name stays a ``str``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

_CODE: dict[str, int] = {}


def code(x: Any) -> Any:
    """A name's integer code (given out in order of first use), a batch's :class:`Codes` as
    plain integers, anything else as it is."""
    if isinstance(x, str):
        found = _CODE.get(x)
        if found is None:
            found = _CODE[x] = len(_CODE)
        return found
    if isinstance(x, Codes):
        return x.view(np.ndarray)
    return x


class Codes(np.ndarray):
    """It compares equal to the names, as a string would, at the cost of an integer compare."""

    def __eq__(self, other: object) -> Any:
        found = _CODE.get(other) if type(other) is str else None  # (the common case, inline)
        return np.equal(self.view(np.ndarray), code(other) if found is None else found)

    def __ne__(self, other: object) -> Any:
        found = _CODE.get(other) if type(other) is str else None
        return np.not_equal(self.view(np.ndarray), code(other) if found is None else found)

    __hash__ = None
