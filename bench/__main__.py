"""Collect the figures of every ``bench/bench_*.py`` module (its ``run()`` rows) into one table.

``--only NAME`` runs one module (``core`` or ``bench_core``); ``--quick`` asks the modules that
accept a ``quick`` keyword for a smaller, faster measurement.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import pkgutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from bench import machine


def modules() -> list[str]:
    here = Path(__file__).resolve().parent
    return sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    p.add_argument("--only", metavar="NAME", help="one module, e.g. core or bench_study")
    p.add_argument("--quick", action="store_true", help="smaller measurements where supported")
    args = p.parse_args(argv)
    names = modules()
    if args.only:
        want = args.only if args.only.startswith("bench_") else f"bench_{args.only}"
        if want not in names:
            p.error(f"no benchmark {args.only!r}; choose from {', '.join(names)}")
        names = [want]
    width = 78
    print(machine.line())
    for name in names:
        module = importlib.import_module(f"bench.{name}")
        run = module.run
        kwargs = (
            {"quick": True} if args.quick and "quick" in inspect.signature(run).parameters else {}
        )
        t0 = time.perf_counter()
        rows = run(**kwargs)
        print(f"== {name} ({time.perf_counter() - t0:.1f} s)")
        for label, value in rows:
            print(f"  {label:<{width}} {value}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
