"""The batch's compiled loops: declared once per function, cached by a digest of every source
they compile from, in folders that two checkouts sharing one environment both keep."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import pytest


def test_the_kernels_cache_is_named_by_every_source_they_compile_from(tmp_path: Path) -> None:
    """numba's own cache checks only the file of the function it caches: a kernel that calls a
    function from another file kept that function's old code after an edit (seen: a changed
    ``robot.advance`` helper went unnoticed). The directory is therefore named by a digest of
    the packages the compiled functions live in, so any edit there compiles afresh, and an
    edit elsewhere (the study, the API) keeps the cache."""
    from app.core import kernels

    assert str(kernels.CACHE_DIR) == numba.config.CACHE_DIR  # type: ignore[attr-defined]
    assert kernels.CACHE_DIR.name == kernels.source_digest()[:16]
    copy = tmp_path / "app"
    shutil.copytree(
        kernels.cache.APP_DIR, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so")
    )
    before = kernels.source_digest(copy)
    assert before == kernels.source_digest()
    for rel in (
        "sim/robot.py",
        "core/num.py",
        "control/goals.py",
        "operators/human.py",
        "episode/metrics.py",
    ):
        path = copy / rel
        text = path.read_text()
        path.write_text(text + "\n# edited\n")
        assert kernels.source_digest(copy) != before, rel
        path.write_text(text)
    for rel in ("experiments/engine.py", "episode/batch.py", "api/app.py"):
        (copy / rel).write_text((copy / rel).read_text() + "\n# edited\n")
    assert kernels.source_digest(copy) == before


def _mixed(flag: bool, count: int, x: float) -> tuple[float, float]:
    return (x / count if count != 0.0 else flag, x * flag + count)


def test_a_pattern_compiles_when_it_recurs_and_gives_the_python_stand_ins_bits(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A kernel meets its operands' types in patterns (which are numbers, which arrays, of
    which dtype). A pattern met fewer than COMPILE_AFTER times runs the plain function run by
    run in Python (a batch's first ticks, whose plain-number state never comes back); from
    then on numba's loop. Both cast bools and integers to floats and give the same bits."""
    from app.core import kernel, kernels

    monkeypatch.setattr(kernels, "COMPILE_AFTER", 2)
    runs = kernel.kernel_of(_mixed).rows  # (the loop itself: the decorator calls it for arrays)
    flags = np.array([True, False, True, False])
    counts = np.array([0, 2, 3, 0])
    x = np.array([1.5, -2.0, 0.25, 1e300])
    before = kernels.compiled(_mixed)
    stand_in = runs(flags, counts, x)
    assert kernels.compiled(_mixed) == before  # met once: Python
    loop = runs(flags, counts, x)
    assert kernels.compiled(_mixed) == before + 1  # met twice: compiled
    want = [_mixed(float(f), float(c), float(v)) for f, c, v in zip(flags, counts, x, strict=True)]
    for got in (stand_in, loop):
        assert [(float(a), float(b)) for a, b in zip(*got, strict=True)] == want
    numbers = runs(True, 3, x)  # numbers stand for every run
    assert [float(a) for a in numbers[0]] == [float(v) / 3.0 for v in x]
    for _ in range(2):  # the stand-in, then the loop
        with pytest.raises(ValueError, match="arrays of one N"):
            runs(flags, counts[:3], x)
        with pytest.raises(ValueError, match="no operand is an"):
            runs(True, 3, 1.0)


@dataclass(frozen=True, slots=True)
class _Pair:
    a: float
    v: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _times(x: float, k: float) -> float:  # (a helper of another package's: compiled with it)
    return x * k


def _scaled(p: _Pair, k: float, rows: tuple[tuple[float, float], ...]) -> tuple[_Pair, bool]:
    return _Pair(_times(p.a, k) + rows[1][0], (_times(p.v[0], k), p.v[1], p.a)), p.a > k


def _named(p: _Pair, name: str) -> float:
    return p.a


def test_a_layout_comes_from_the_annotations_and_a_batch_gets_the_results_types(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A per-run function's operands and results are laid out from its annotations (a
    dataclass field by field, a Vec3 as three numbers, a table whole); one run calls the
    function itself, a batch gets the result's own types holding (N,) arrays, each run's
    numbers those of the run alone (the Python stand-in, then the compiled loop). A function
    of another package than the app (this test module, a lab's law) has its helpers from its
    own module compiled with it. An operand of another kind is a clear error."""
    from app.core import kernel, kernels

    fn = kernel.per_run(_scaled)
    rows = ((1.0, 2.0), (0.5, 4.0))
    one = fn(_Pair(2.0, (1.0, 2.0, 3.0)), 3.0, rows)
    assert one == _scaled(_Pair(2.0, (1.0, 2.0, 3.0)), 3.0, rows)
    a = np.array([1.0, 4.0, -2.0])
    for compiled in (0, 1):
        monkeypatch.setattr(kernels, "COMPILE_AFTER", 3 - compiled)  # (met once, then twice)
        many, over = fn(_Pair(a, (a, 2.0, 3.0)), 3.0, rows)  # type: ignore[arg-type]
        assert kernels.compiled(_scaled) == compiled
        assert isinstance(many, _Pair) and isinstance(many.a, np.ndarray)
        for j in range(3):
            alone, flag = _scaled(_Pair(float(a[j]), (float(a[j]), 2.0, 3.0)), 3.0, rows)
            assert (float(many.a[j]), *(float(x[j]) for x in many.v)) == (alone.a, *alone.v)
            assert bool(over[j]) == flag
    with pytest.raises(TypeError, match=r"_named\(name\).*not <class 'str'>"):
        kernel.per_run(_named)


def test_the_kernels_load_without_scipy_and_leave_it_importable() -> None:
    """A batch worker skips numba's BLAS probe (scipy.linalg, a quarter of a second of its
    start); scipy.linalg still imports as ever afterwards, in the same process."""
    code = (
        "import sys\n"
        "import app.core.kernels, app.core.kernel\n"
        "assert 'scipy.linalg' not in sys.modules\n"
        "import scipy.linalg, scipy.stats\n"
        "assert scipy.linalg.norm([3.0, 4.0]) == 5.0\n"
    )
    env = {**os.environ, "SGM_ACCEL": "0"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=120)


TWO_RUNS = """
import json
import numpy as np
from app.core import kernels
from app.control.tick import velocity_one

kernels.COMPILE_AFTER = 1
n = np.arange(3.0)
v = velocity_one((n, -n, n), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, 0.01, 0.05)
loop = velocity_one.kernel._loop.dispatcher
print(json.dumps({
    "dir": str(kernels.CACHE_DIR),
    "hits": sum(loop.stats.cache_hits.values()),
    "misses": sum(loop.stats.cache_misses.values()),
    "vx": [float(x) for x in v[0]],
}))
"""


def test_two_checkouts_sharing_one_cache_keep_each_others_compiled_code(tmp_path: Path) -> None:
    """Two copies of app/ with different sources (two checkouts sharing one virtual
    environment, so one cache base): each compiles into its own folder, neither removes the
    other's (nor any other folder) on import, and the first then loads its loop from its
    cache, compiling nothing. Only ``sgm accel clean`` prunes, and it keeps its own. (The
    smallest kernel, the tip's velocity, stands for all: the cache is one per source digest.)"""
    from app.core import kernels

    base = tmp_path / "cache"
    other = base / "kernels" / "0123456789abcdef"  # (an older source's folder)
    other.mkdir(parents=True)
    (base / "accel" / "fedcba9876543210").mkdir(parents=True)
    checkouts = [tmp_path / "a", tmp_path / "b"]
    for k, root in enumerate(checkouts):
        skip = shutil.ignore_patterns("__pycache__", "*.so")
        shutil.copytree(kernels.cache.APP_DIR, root / "app", ignore=skip)
        robot = root / "app" / "sim" / "robot.py"
        robot.write_text(robot.read_text() + f"\n# checkout {k}\n")
    env = {**os.environ, "SGM_CACHE_DIR": str(base), "SGM_ACCEL": "0"}
    env.pop("NUMBA_CACHE_DIR", None)

    def run(root: Path) -> dict[str, object]:
        done = subprocess.run(
            [sys.executable, "-c", TWO_RUNS],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
        return json.loads(done.stdout)  # type: ignore[no-any-return]

    a, b = run(checkouts[0]), run(checkouts[1])
    assert a["dir"] != b["dir"]
    assert Path(str(a["dir"])).parent == Path(str(b["dir"])).parent == base / "kernels"
    assert a["misses"] == 1 and b["misses"] == 1  # each compiled its own loop
    assert a["vx"] == b["vx"]
    again = run(checkouts[0])
    assert again["misses"] == 0 and again["hits"] == 1  # the first's loop, kept and loaded
    assert other.is_dir() and (base / "accel" / "fedcba9876543210").is_dir()
    clean = subprocess.run(
        [sys.executable, "-m", "app.cli", "accel", "clean"],
        cwd=checkouts[1],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    assert str(other) in clean.stdout
    assert not other.exists() and not Path(str(a["dir"])).exists()
    assert Path(str(b["dir"])).is_dir()  # its own folder stays
