"""Where a result was measured: the machine, the commit and the date, recorded with it."""

from __future__ import annotations

import os
import platform
import subprocess
from datetime import datetime, timezone


def machine() -> dict:
    """A short description of where a result was measured (run in the repository for the
    commit; ``+uncommitted changes`` when the code differs from it)."""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
        changed = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--untracked-files=no",
                "src",
                ":(glob)benchmarks/*.py",
            ],
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        if commit and changed:
            commit += "+uncommitted changes"
    except OSError:
        commit = ""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "git_commit": commit,
        "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M"),
    }


def machine_line(m: dict) -> str:
    return (
        f"Machine: {m['platform']}, {m['cpu_count']} CPUs, Python {m['python']}; "
        f"commit {m['git_commit']}; {m['date_utc']} UTC."
    )
