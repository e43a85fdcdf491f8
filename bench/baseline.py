"""Another commit of this project, checked out beside this one, to benchmark side by side.

``checkout(COMMIT)`` makes a git worktree of it under ``out/baseline/<sha>`` with its own
environment, made by that commit's own ``make`` target (so it runs with what it declared),
once; later calls reuse it. A ``Tree`` says where a tree is and which Python runs it, so a
benchmark can run the same command in both and report ratios measured in one run on one
machine (these machines differ by 2x from day to day; a ratio does not).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Tree:
    root: Path
    python: Path
    label: str

    def command(self, *args: str) -> list[str]:
        """``asr-swarm ARGS`` as this tree runs it (with ``cwd=self.root``)."""
        return [str(self.python), "-m", "asr_swarm", *args]


HERE = Tree(ROOT, Path(sys.executable), "this tree")


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()  # fmt: skip


def checkout(commit: str) -> Tree:
    """The worktree of ``commit`` with its environment made (minutes, the first time)."""
    try:
        sha = _git("rev-parse", "--verify", f"{commit}^{{commit}}")
    except subprocess.CalledProcessError:
        raise SystemExit(f"--baseline {commit}: not a commit of this repository") from None
    where = ROOT / "out" / "baseline" / sha[:12]
    if not (where / ".git").exists():
        where.parent.mkdir(parents=True, exist_ok=True)
        _git("worktree", "add", "--detach", str(where), sha)
    if not (where / ".venv" / ".installed").exists():
        print(f"making {where.relative_to(ROOT)}/.venv (its own `make`) ...", file=sys.stderr)
        subprocess.run(["make", "-C", str(where), ".venv/.installed"], check=True)
    return Tree(where, where / ".venv" / "bin" / "python", sha[:8])
