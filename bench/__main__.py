"""Run every benchmark: each ``bench/bench_*.py`` module's ``main()``, sorted by name.

Run as ``python -m bench``; exits 1 if any of them fails.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import traceback

import bench


def main() -> int:
    names = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name[:6] == "bench_")
    failed = []
    for name in names:
        print(f"## {name}\n", flush=True)
        try:
            entry = getattr(importlib.import_module(f"bench.{name}"), "main", None)
            if not callable(entry):
                raise TypeError(f"bench.{name} has no main()")
            entry()
        except Exception:
            traceback.print_exc()
            failed.append(name)
        print(flush=True)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
