"""The per-run functions compiled for a batch: one numpy call for N runs.

A batch (:mod:`app.study.batch`) would otherwise pay numpy's per-call overhead for every
operation of its arithmetic. The plain scalar definitions (the very functions one run calls)
are compiled with numba and looped over the runs by a generalized ufunc (:func:`per_run`), so
each is one call per tick whatever it does inside; numbers given as Python floats broadcast to
every run. Compiled without fast-math: the same IEEE operations in the same order as one run.
The core's are here; the controller's, the simulator's and the operator's sit in their own
packages (``kernels.py``), each built with :func:`per_run`.

numba is imported only by these modules, and only a batch imports them. The compiled code is
cached on disk, in a directory named by a digest of every source it may be compiled from
(:func:`source_digest`): numba's own cache checks only the file of the function it caches,
so a kernel would otherwise keep the old code of a function it calls from another file. Each
kernel is compiled (or loaded) under a lock on that directory: numba writes a generalized
ufunc's cache in two files, and two processes compiling one at once (two test workers, the
batch engine's two) can leave a pair that crashes every later call (numba issue #10128; seen
here once, a segfault in the robot's kernel after a parallel test run).

The compiled code may evaluate both sides of a guarded division (``x / r if r > 0 else 1``)
and keep the right one, which sets the CPU's invalid or divide flag for a 0/0 it never uses;
numpy would report that as a warning, so the kernels' calls leave those two flags unreported
(their results are the scalar code's: tests/sim/test_robot.py, tests/control/test_kinematics.py).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import inspect
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable

from app.core import draws, num
from app.core import kinematics as kin

APP_DIR = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "control", "sim", "operators")  # every compiled function lives in these


def source_digest(root: Path = APP_DIR) -> str:
    """A digest of the packages' sources (and numba's version): the kernels' cache key."""
    h = hashlib.sha256(numba.__version__.encode())
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir() -> Path:
    """This source's cache directory; the default base keeps no other (older sources')."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    base = Path(given) if given else Path(sys.prefix) / "sgm-kernels"
    here = base / source_digest()
    if not given and base.is_dir():
        for old in base.iterdir():
            if old != here and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
    return here


CACHE_DIR = _cache_dir()
numba.config.CACHE_DIR = str(CACHE_DIR)  # type: ignore[attr-defined]  # (read at each decoration)


@contextlib.contextmanager
def _compiling() -> Iterator[None]:
    """One process at a time compiles into (or loads from) the cache directory."""
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    with open(CACHE_DIR / ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # (released when the file closes)
        yield


def per_run(
    fn: Callable[..., tuple[Any, ...]], n_out: int, *, tables: int = 0
) -> Callable[..., tuple[Any, ...]]:
    """``fn`` compiled and looped over a batch's runs: called with its arguments as floats or
    (N,) arrays, it returns its ``n_out`` results as (N,) arrays.

    ``fn`` takes plain floats and returns a tuple of ``n_out`` floats; its last ``tables``
    parameters may instead be (n, k) arrays that every run reads (the scene's points). A
    generalized ufunc's kernel has one parameter per operand, so its source is written here.
    """
    n_in = len(inspect.signature(fn).parameters)
    if n_in + n_out > 64:
        raise ValueError(f"{fn.__qualname__}: {n_in} + {n_out} operands, a ufunc takes 64")
    name = f"_{fn.__module__.replace('.', '_')}_{fn.__name__}_runs"
    ins = [f"i{k}" for k in range(n_in)]
    outs = [f"o{k}" for k in range(n_out)]
    src = f"def {name}({', '.join(ins + outs)}):\n    r = _fn({', '.join(ins)})\n"
    src += "".join(f"    o{k}[0] = r[{k}]\n" for k in range(n_out))
    scope = {"_fn": numba.njit(cache=True)(fn), "__name__": __name__}  # (a module to cache by)
    exec(compile(src, __file__, "exec"), scope)
    scalars = n_in - tables
    types = ["float64"] * scalars + ["float64[:, :]"] * tables + ["float64[:]"] * n_out
    layout = ",".join(["()"] * scalars + ["(n,k)"] * tables) + "->" + ",".join(["()"] * n_out)
    with _compiling():
        ufunc = numba.guvectorize([f"void({', '.join(types)})"], layout, cache=True)(scope[name])

    def call(*args: Any) -> tuple[Any, ...]:
        with np.errstate(invalid="ignore", divide="ignore"):  # (compiled guards: above)
            return ufunc(*args)

    call.__doc__ = f":func:`{fn.__module__}.{fn.__qualname__}` per run: {n_out} (N,) arrays."
    return call


register_jitable(kin.steering_inverse_scalar)  # callable from compiled code: compiled with it
register_jitable(num.clamp_float)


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


with _compiling():  # (now, with its types: under the lock as the ufuncs are)
    _uniforms = numba.njit("void(uint64[:], uint64[:], int64, float64[:, :])", cache=True)(
        _uniforms_into
    )


def uniforms(keys: Any, count: Any, k: int) -> Any:
    """:meth:`app.core.draws.Streams.uniforms`' numbers: (N, k) uniforms in [0, 1), draw
    ``count + j`` of each run's stream (SplitMix64's output function, as ``draws._mix``)."""
    out = np.empty((keys.shape[0], k))
    _uniforms(keys, count, k, out)
    return out
