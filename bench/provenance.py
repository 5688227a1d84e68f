"""Where a benchmark's numbers come from: the commit of the tree that made them, and the
machine."""
from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def commit():
    """The short hash of HEAD of this checkout, or 'unknown' outside git."""
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu():
    """The machine's processor, as /proc/cpuinfo names it ('?' where it does not)."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((ln.split(":", 1)[1].strip() for ln in f
                         if ln.startswith("model name")), "?")
    except OSError:
        return "?"
