"""What the equivalence benchmarks share (benchmarks/twin_equivalence.py, benchmarks/api_equivalence.py):
an earlier revision checked out beside this checkout, and one side of a comparison run in a child
process with its tree's code first on the path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def worktree(revision: str) -> Iterator[Path]:
    """``revision`` checked out in a temporary git worktree (removed afterwards): its root."""
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "other"
        git = ["git", "-C", str(ROOT), "worktree"]
        subprocess.run([*git, "add", "--detach", str(other), revision], check=True, stdout=subprocess.DEVNULL)
        try:
            yield other
        finally:
            subprocess.run([*git, "remove", "--force", str(other)], check=False)


def run_side(
    script: str, tree: Path, out: Path, timeout_s: float | None = None, drop_prefix: str | None = None
) -> dict[str, Any]:
    """``script --run out`` in the checkout at ``tree`` (its code first on the path; variables
    starting with ``drop_prefix`` left out of its environment), and the JSON it wrote."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    if drop_prefix:
        env = {k: v for k, v in env.items() if not k.startswith(drop_prefix)}
    subprocess.run([sys.executable, script, "--run", str(out)], cwd=tree, env=env, check=True, timeout=timeout_s)
    data: dict[str, Any] = json.loads(out.read_text())
    return data
