"""Files written whole or not at all: write a temporary file, then rename it.

A run or sweep killed mid-write leaves the old file (or none), never half of one, so a
resubmitted job can trust every table it finds.
"""
from __future__ import annotations

import csv
from pathlib import Path


def write_text(path, text):
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def write_csv(path, rows, fieldnames=None):
    """A list of dicts as CSV (columns: ``fieldnames``, default the first row's keys)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fieldnames or rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
