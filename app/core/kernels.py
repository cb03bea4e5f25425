"""The numba loops that run a per-run function (:func:`app.core.kernel.per_run`) over a batch.

A batch (:mod:`app.episode.batch`) would otherwise pay numpy's per-call overhead for every
operation of its arithmetic. The plain scalar definitions (the very functions one run calls) are
compiled with numba and looped over the runs by a numba function written from each one's layout
(:func:`loop_of`), so each is one call per tick whatever it does inside; numbers given as Python
floats stand for every run. A dataclass operand or result is a NamedTuple with its fields here
(numba builds no dataclasses). Compiled without fast-math: the same IEEE operations in the same
order as one run. The helpers a per-run function calls (plain functions of the app, or of the
function's own module: a lab's law) are compiled with it, found by their names.

numba is imported only by this module, and only a batch imports it. The compiled code is cached
on disk, in the folder of :mod:`app.core.cache` named by a digest of every source it may be
compiled from: numba's own cache checks only the file of the function it caches, so a loop
would otherwise keep the old code of a function it calls from another file (a per-run function
of another package is cached by its own file, as numba caches it). Each pattern of
operand types is compiled (or loaded) under that folder's lock: two processes compiling one at
once (two test workers, the batch engine's two) could otherwise race on its cache files (numba
issue #10128). Nothing is deleted here: ``sgm accel clean`` prunes the folders of old sources.

Compiled code raises no numpy warnings: a guarded division (``x / r if r > 0 else 1``) whose
unused side is a 0/0 only sets a CPU flag, and the results are the scalar code's
(tests/sim/test_robot.py, tests/control/test_kinematics.py).
"""

from __future__ import annotations

import inspect
import math
import os
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import types as nbtypes
from numba.extending import overload, register_jitable

from app.core import cache, draws
from app.core import kernel as kn


def _arrays_without_blas() -> None:
    """Load numba's array support without its BLAS probe. The probe imports scipy.linalg for
    ``np.dot`` and numba's linear algebra, which no kernel calls; it took 0.25-0.3 s of every
    batch worker's start (2026-12-24). Where scipy.linalg is loaded already, nothing changes."""
    if "scipy.linalg" in sys.modules:
        import numba.np.arraymath

        return
    sys.modules["scipy.linalg"] = None  # type: ignore[assignment]  # (the probe: no BLAS)
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules["scipy.linalg"]  # (a later import of scipy.linalg loads it as ever)


_arrays_without_blas()


def source_digest(root: Path = cache.APP_DIR) -> str:
    """A digest of the sources (and numba's version): the loops' cache key."""
    return cache.digest(f"numba {numba.__version__}", root)


def _cache_dir() -> Path:
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given) / source_digest()[:16]
    return cache.folder("kernels", source_digest())


CACHE_DIR = _cache_dir()
numba.config.CACHE_DIR = str(CACHE_DIR)  # type: ignore[attr-defined]  # (read at each decoration)


_MISMATCH = "a batch's operands are numbers or (N,) arrays of one N"  # (compiled and Python)


def _at(x: Any, j: Any) -> Any:  # (compiled only: its overload below)
    raise NotImplementedError


@overload(_at)
def _at_typed(x: Any, j: Any) -> Any:
    """Run ``j``'s value of an operand as a float: an (N,) array's element, or the number
    itself (one value for every run), cast as numpy casts bools and integers to floats."""
    if isinstance(x, nbtypes.Array):
        if isinstance(x.dtype, nbtypes.Boolean):

            def flag(x: Any, j: Any) -> Any:
                return 1.0 if x[j] else 0.0

            return flag

        def element(x: Any, j: Any) -> Any:
            return float(x[j])

        return element
    if isinstance(x, nbtypes.Boolean):

        def truth(x: Any, j: Any) -> Any:
            return 1.0 if x else 0.0

        return truth

    def number(x: Any, j: Any) -> Any:
        return float(x)

    return number


def _runs(x: Any, n: Any) -> Any:  # (compiled only: its overload below)
    raise NotImplementedError


@overload(_runs)
def _runs_typed(x: Any, n: Any) -> Any:
    """The batch's size so far (``n``, -1 before the first array) checked against an operand."""
    if not isinstance(x, nbtypes.Array):

        def same(x: Any, n: Any) -> Any:
            return n

        return same

    def size(x: Any, n: Any) -> Any:
        if x.ndim != 1 or (n >= 0 and x.shape[0] != n):
            raise ValueError(_MISMATCH)
        return x.shape[0]

    return size


COMPILE_AFTER = 3  # a loop's pattern of operand types met this often is compiled (or loaded)
_NO_ARRAY = "no operand is an (N,) array: one run calls the plain function"


def _at_py(x: Any, j: int) -> float:
    """:func:`_at` in Python: the stand-in's operand of run ``j``, as a float."""
    return float(x[j]) if isinstance(x, np.ndarray) else float(x)


def _runs_py(x: Any, n: int) -> int:
    """:func:`_runs` in Python."""
    if not isinstance(x, np.ndarray):
        return n
    if x.ndim != 1 or (n >= 0 and x.shape[0] != n):
        raise ValueError(_MISMATCH)
    return int(x.shape[0])


_JITABLE: set[Callable[..., Any]] = set()
_SCALARS = (nbtypes.Integer, nbtypes.Boolean)


def _compile_with(fn: Callable[..., Any], home: str = "") -> dict[str, Any]:
    """Make the plain functions that ``fn`` calls by name (``f(...)`` or ``mod.f(...)``),
    the app's and those of ``fn``'s own module (``home``: a lab's law), callable from compiled
    code, compiled with it, down the calls; returns the names of ``fn``'s globals that a
    compiled copy must see otherwise (a per-run function: its plain definition)."""
    swap: dict[str, Any] = {}
    code, scope = fn.__code__, fn.__globals__
    home = home or fn.__module__
    for name in code.co_names:
        found = scope.get(name)
        if isinstance(found, types.ModuleType):
            for attr in code.co_names:
                _jitable(getattr(found, attr, None), home)
        elif callable(found):
            plain = getattr(found, "__wrapped__", found)
            if plain is not found and isinstance(getattr(found, "kernel", None), kn.Kernel):
                swap[name] = plain
            _jitable(plain, home)
    return swap


def _jitable(f: Any, home: str) -> None:
    if (
        isinstance(f, types.FunctionType)
        and (f.__module__.startswith("app.") or f.__module__ == home)
        and f not in _JITABLE
    ):
        _JITABLE.add(f)
        _compile_with(f, home)
        register_jitable(f)


class _Loop:
    """A kernel's numba loop: a pattern of operand types met fewer than :data:`COMPILE_AFTER`
    times runs the plain function run by run in Python (a batch's first ticks, as plain numbers,
    give patterns that never come back); from then on it is compiled (or loaded), under the
    cache's lock, and numba's loop runs it. The loop compiles nothing by itself (its compiling
    is disabled), so each compile is one this class asked for."""

    def __init__(self, dispatcher: Any, stand_in: Callable[..., Any]) -> None:
        self.dispatcher = dispatcher
        self.stand_in = stand_in
        self.met: dict[tuple[Any, ...], int] = {}
        self.ready = False  # whether one pattern is compiled (numba's own list is costly to ask)

    def __call__(self, *operands: Any) -> Any:
        if self.ready:
            try:
                return self.dispatcher(*operands)
            except TypeError:  # (no compiled loop takes these types: a new pattern)
                pass
        # numbers compile as floats (``_at`` makes every number a float): an int or a bool then
        # converts to it safely, and no float ever converts to an int (the loop's compiling is
        # disabled, and numba then allows unsafe conversions)
        types_ = (self.dispatcher.typeof_pyval(a) for a in operands)
        sig = tuple(nbtypes.float64 if isinstance(t, _SCALARS) else t for t in types_)
        if sig in self.dispatcher.overloads:
            return self.dispatcher(*operands)  # (it raises the error)
        self.met[sig] = seen = self.met.get(sig, 0) + 1
        if seen < COMPILE_AFTER:
            return self.stand_in(*operands)
        with cache.locked(CACHE_DIR):
            self.dispatcher.disable_compile(False)
            try:
                self.dispatcher.compile(sig)
            finally:
                self.ready = bool(self.dispatcher.signatures)
                self.dispatcher.disable_compile(self.ready)
        return self.dispatcher(*operands)


def loop_of(kernel: kn.Kernel) -> _Loop:
    """A kernel's loop: its operands (numbers or (N,) arrays; tables whole) in, its results'
    numbers out as the rows of one (width, N) array (one array to hand to Python: a generalized
    ufunc took twice as long a call, mostly numpy's cost per operand)."""
    fn = kernel.fn
    name = f"_{fn.__module__.replace('.', '_')}_{fn.__name__}_runs"
    n_in = sum(shape.width for shape in kernel.ins)
    ins = [f"i{k}" for k in range(n_in)]
    mirrors: dict[str, Any] = {}
    names: dict[type, str] = {}

    def record(shape: kn.Shape) -> str:
        assert shape.cls is not None
        label = names.setdefault(shape.cls, f"_R{len(names)}")
        mirrors[label] = kn.mirror(shape.cls)
        return label

    at = iter(ins[k] if k in kernel.tables else f"_at({ins[k]}, j)" for k in range(n_in))
    call = ", ".join(kn.build(shape, at, record) for shape in kernel.ins)
    results = list(kn.leaves("r", kernel.out))
    src = f"def {name}({', '.join(ins)}):\n    n = -1\n"
    src += "".join(f"    n = _runs({ins[k]}, n)\n" for k in range(n_in) if k not in kernel.tables)
    src += "    if n < 0:\n        raise ValueError(_NO_ARRAY)\n"
    src += f"    out = np.empty(({len(results)}, n))\n    for j in range(n):\n"
    src += f"        r = _fn({call})\n"
    src += "".join(f"        out[{k}, j] = {ex}\n" for k, ex in enumerate(results))
    src += "    return out\n"
    swap = _compile_with(fn)
    for cls in {c for shape in (*kernel.ins, kernel.out) for c in kn.records(shape)}:
        swap.update({k: kn.mirror(cls) for k, v in fn.__globals__.items() if v is cls})
    plain = types.FunctionType(
        fn.__code__, {**fn.__globals__, **swap}, fn.__name__, fn.__defaults__, fn.__closure__
    )
    plain.__module__, plain.__qualname__ = fn.__module__, fn.__qualname__
    base = {"np": np, "_NO_ARRAY": _NO_ARRAY, **mirrors}
    compiled = {**base, "_fn": numba.njit(plain), "_at": _at, "_runs": _runs}
    compiled["__name__"] = __name__  # (a module to cache by)
    python = {**base, "_fn": fn, "_at": _at_py, "_runs": _runs_py}
    # numba's cache checks the file a loop is compiled from: the app's loops are named here (the
    # folder's digest covers every source of the app), another package's by its own file
    here = __file__ if fn.__module__.startswith("app.") else inspect.getfile(fn)
    exec(compile(src, here, "exec"), compiled)
    exec(compile(src, f"<stand-in of {fn.__qualname__}>", "exec"), python)
    return _Loop(numba.njit(cache=True)(compiled[name]), python[name])


def compiled(fn: Callable[..., Any]) -> int:
    """How many patterns of operands the loop of per-run function ``fn`` has compiled (or
    loaded)."""
    loop = kn.kernel_of(fn)._loop
    return 0 if loop is None else len(loop.dispatcher.signatures)  # type: ignore[attr-defined]


@overload(math.dist)
def _dist_typed(p: Any, q: Any) -> Any:
    """``math.dist`` of two 3-vectors in compiled code: the square root of the summed squares, as
    :func:`app.core.num.dist` takes it for a batch (CPython's own can differ in the last bit)."""
    if isinstance(p, nbtypes.UniTuple) and isinstance(q, nbtypes.UniTuple) and p.count == 3:

        def dist(p: Any, q: Any) -> Any:
            return math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)

        return dist
    return None


_GOLDEN, _M1, _M2 = draws._GOLDEN, draws._M1, draws._M2  # SplitMix64's, as draws._mix
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)
_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def _uniforms_into(keys: Any, count: Any, k: int, out: Any) -> None:
    for i in range(keys.shape[0]):
        for j in range(k):
            z = keys[i] + (count[i] + np.uint64(j)) * _GOLDEN
            z = (z ^ (z >> _S30)) * _M1
            z = (z ^ (z >> _S27)) * _M2
            z = z ^ (z >> _S31)
            out[i, j] = np.float64(z >> _S11) * _UNIT


with cache.locked(CACHE_DIR):  # (now, with its types: under the lock as the loops are)
    _uniforms = numba.njit("void(uint64[:], uint64[:], int64, float64[:, :])", cache=True)(
        _uniforms_into
    )


register_jitable(draws.box_muller)


@register_jitable
def _unit(key: Any, c: Any) -> Any:
    """Draw ``c`` of the stream ``key`` (as :func:`_uniforms_into` draws it)."""
    z = key + c * _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return np.float64(z >> _S11) * _UNIT


def _normals_into(keys: Any, count: Any, k: int, block: int, out: Any) -> None:
    p = (k + 1) // 2  # draws.pairs(k)
    for i in range(keys.shape[0]):
        for b in range(block):
            at = count[i] + np.uint64(2 * p * b)
            for j in range(0, k, 2):  # normals j and j + 1 from draws j and j + 1
                u1, u2 = _unit(keys[i], at + np.uint64(j)), _unit(keys[i], at + np.uint64(j + 1))
                z = draws.box_muller(u1, u2)
                out[i, b, j] = z[0]
                if j + 1 < k:
                    out[i, b, j + 1] = z[1]


with cache.locked(CACHE_DIR):  # (as the uniforms: under the lock as the loops are)
    _normals = numba.njit("void(uint64[:], uint64[:], int64, int64, float64[:, :, :])", cache=True)(
        _normals_into
    )


def normals(keys: Any, count: Any, k: int, block: int) -> Any:
    """:meth:`app.core.draws.Streams.normals`' numbers: (N, block, k) standard normals, two at a
    time (:func:`app.core.draws.box_muller` of a block's draws j and j + 1, for even j)."""
    out = np.empty((keys.shape[0], block, k))
    _normals(keys, count, k, block, out)
    return out


def uniforms(keys: Any, count: Any, k: int) -> Any:
    """:meth:`app.core.draws.Streams.uniforms`' numbers: (N, k) uniforms in [0, 1), draw
    ``count + j`` of each run's stream (SplitMix64's output function, as ``draws._mix``)."""
    out = np.empty((keys.shape[0], k))
    _uniforms(keys, count, k, out)
    return out
