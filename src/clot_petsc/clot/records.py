"""The clot's journal: its event log and its per-step diagnostics, and what a run
reports of them (summary.json, events.json, diagnostics.csv)."""
from __future__ import annotations

import json

import numpy as np

from ..io.atomic import write_csv, write_text


class ClotRecords:
    """Events and diagnostics of one clot.

    Parameters
    ----------
    scales : clot_petsc.units.Scales
        For the physical time of every event.
    labels : (n_beads,) int
        The fragment label of every bead at the start (to tell new pieces).

    Attributes
    ----------
    events : list of dict
        One dict per event: ``step``, ``t``, ``t_phys``, ``event`` (``snap``,
        ``fragment``, ``embolus_exit``, ``lysed``, ``snap_through``) and its data.
    history : list of dict
        One dict of diagnostics per step.
    emboli_exited : int
    labels_prev : ndarray
        The fragment labels at the last labelling that followed a snap.
    """

    def __init__(self, scales, labels):
        self.scales = scales
        self.events, self.history = [], []
        self.emboli_exited = 0
        self.labels_prev = labels

    def event(self, step, t, kind, **data):
        self.events.append(dict(step=int(step), t=float(t),
                                t_phys=float(self.scales.physical_time(t)), event=kind, **data))

    def exited(self, step, t, beads, area):
        """An embolus of ``beads`` beads and area ``area`` left through the outflow."""
        self.emboli_exited += 1
        self.event(step, t, "embolus_exit", beads=beads, area=area)

    def new_fragments(self, step, t, frags, active):
        """One 'fragment' event per piece that broke off in this step.

        Fragments only ever split, so every new fragment lies inside one fragment of the
        last labelling.  Of the pieces of one old fragment, the anchored one (or else the
        one with the most beads, the lowest label on a tie) carries it on; each other
        piece is new.  Beads of emboli that left the channel (inactive, bondless) are no
        pieces.  So the log lists each embolus once, when it forms.
        """
        prev = self.labels_prev
        self.labels_prev = frags.labels
        # the first active bead of each fragment (one pass) and the old fragment it was in
        act = np.flatnonzero(active)
        fr, first = np.unique(frags.labels[act], return_index=True)
        pieces = {}
        for f, b in zip(fr.tolist(), act[first].tolist()):
            pieces.setdefault(int(prev[b]), []).append(f)
        for old, fs in pieces.items():
            if len(fs) < 2:
                continue
            keep = max(fs, key=lambda f: (bool(frags.anchored[f]), int(frags.count[f]), -f))
            for f in fs:
                if f != keep:
                    self.event(step, t, "fragment", beads=int(frags.count[f]),
                                area=float(frags.area[f]),
                                centroid=frags.centroid[f].tolist(),
                                embolus=bool(frags.embolus[f]), broke_from=old)

    # ------------------------------------------------------------ reports
    def emboli(self):
        """The 'fragment' events of the emboli formed so far."""
        return [e for e in self.events if e["event"] == "fragment" and e["embolus"]]

    def first(self):
        """{'first_snap': ..., 'first_embolus': ...}: step, t and physical seconds of
        each, or None."""
        out = {}
        for key, hits in (("first_snap", [e for e in self.events if e["event"] == "snap"]),
                          ("first_embolus", self.emboli())):
            out[key] = ({"step": hits[0]["step"], "t": hits[0]["t"],
                         "t_phys_s": hits[0]["t_phys"]} if hits else None)
        return out

    def write(self, out):
        """diagnostics.csv (one row a step) and events.json, each written then renamed."""
        if self.history:
            write_csv(out / "diagnostics.csv", self.history)
        write_text(out / "events.json", json.dumps(self.events, indent=1) + "\n")

    def arrays(self):
        """The diagnostics so far as one array with its column names, and the event log
        as JSON bytes (for the fields files)."""
        extra = {}
        if self.history:
            cols = list(self.history[0])
            extra["diagnostics"] = np.array([[r[k] for k in cols] for r in self.history],
                                            dtype=float)
            extra["diagnostics_columns"] = np.array(cols, dtype="S")
        extra["events_json"] = np.frombuffer(json.dumps(self.events).encode(), dtype=np.uint8)
        return extra

    def state(self):
        return {"events": self.events, "history": self.history,
                "emboli_exited": self.emboli_exited, "labels_prev": self.labels_prev}

    def set_state(self, st):
        self.events, self.history = list(st["events"]), list(st["history"])
        self.emboli_exited = int(st["emboli_exited"])
        self.labels_prev = np.array(st["labels_prev"], dtype=np.int64)
