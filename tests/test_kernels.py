"""The batch's compiled kernels are cached by a digest of every source they compile from."""

from __future__ import annotations

import shutil
from pathlib import Path

import numba


def test_the_kernels_cache_is_named_by_every_source_they_compile_from(tmp_path: Path) -> None:
    """numba's own cache checks only the file of the function it caches: a kernel that calls a
    function from another file kept that function's old code after an edit (seen: a changed
    ``robot.advance`` helper went unnoticed). The directory is therefore named by a digest of
    the packages the compiled functions live in, so any edit there compiles afresh, and an
    edit elsewhere (the study, the API) keeps the cache."""
    from app.core import kernels

    assert str(kernels.CACHE_DIR) == numba.config.CACHE_DIR  # type: ignore[attr-defined]
    assert kernels.CACHE_DIR.name == kernels.source_digest()
    copy = tmp_path / "app"
    shutil.copytree(kernels.APP_DIR, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    before = kernels.source_digest(copy)
    assert before == kernels.source_digest()
    for rel in ("sim/robot.py", "core/num.py", "control/goals.py", "operators/human.py"):
        path = copy / rel
        text = path.read_text()
        path.write_text(text + "\n# edited\n")
        assert kernels.source_digest(copy) != before, rel
        path.write_text(text)
    for rel in ("study/engine.py", "api/app.py"):
        (copy / rel).write_text((copy / rel).read_text() + "\n# edited\n")
    assert kernels.source_digest(copy) == before
