"""A benchmark's finished runs, kept in one JSON file by key, so that an interrupted study
goes on where it stopped and its report can be remade without running anything."""
from __future__ import annotations

import json


def load(cache):
    """{key: result} of the cache file ``cache`` (a Path), {} where there is none."""
    return json.loads(cache.read_text()) if cache.exists() else {}


def store(cache, result):
    """Add (or replace) ``result`` under its ``result['key']``; the file is replaced
    atomically, so a reader never sees half of it."""
    from clot_petsc.io.atomic import write_text
    data = load(cache)
    data[result["key"]] = result
    write_text(cache, json.dumps(data, indent=1, sort_keys=True) + "\n")
