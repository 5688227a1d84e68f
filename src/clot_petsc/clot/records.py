"""The clot's journal: its event log and its per-step diagnostics, and what a run
reports of them (summary.json, events.json, diagnostics.csv).

The diagnostics grow by a row a step; a checkpoint counts them in diagnostics.csv instead
of carrying them (:mod:`clot_petsc.io.rowfile`), so that its size does not grow with the
run.
"""
from __future__ import annotations

import json

import numpy as np

from ..io.atomic import write_text
from ..io.rowfile import RowFile

#: the file of the diagnostics in the results folder
DIAGNOSTICS = "diagnostics.csv"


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
        ``fragment``, ``debris``, ``embolus_exit``, ``debris_exit``, ``lysed``,
        ``snap_through``) and its data.
    history : list of dict
        One dict of diagnostics per step, every step of the run (those before a restart
        read back from diagnostics.csv).
    table : clot_petsc.io.rowfile.RowFile
        The diagnostics and diagnostics.csv, which keeps them.
    emboli_exited, debris_exited : int
        Free pieces that left through the outflow, of at least the embolus size and
        smaller (by their size as they left).
    labels_prev : ndarray
        The fragment labels at the last labelling that followed a snap.
    """

    def __init__(self, scales, labels):
        self.scales = scales
        self.events = []
        self.table = RowFile(DIAGNOSTICS)
        self.emboli_exited = self.debris_exited = 0
        self.labels_prev = labels
        self._pending = None   # (set_state's count of rows in diagnostics.csv)

    @property
    def history(self):
        """The diagnostics, one dict a step (the rows of :attr:`table`)."""
        return self.table.rows

    def event(self, step, t, kind, **data):
        self.events.append(dict(step=int(step), t=float(t),
                                t_phys=float(self.scales.physical_time(t)), event=kind, **data))

    def exited(self, step, t, beads, area, embolus=True):
        """A free piece of ``beads`` beads and size ``area`` left through the outflow: an
        embolus (``embolus_exit``) or debris (``debris_exit``)."""
        if embolus:
            self.emboli_exited += 1
        else:
            self.debris_exited += 1
        self.event(step, t, "embolus_exit" if embolus else "debris_exit", beads=beads,
                   area=area)

    def new_fragments(self, step, t, frags, active):
        """One event per piece that broke off in this step.

        Fragments only ever split, so every new fragment lies inside one fragment of the
        last labelling.  Of the pieces of one old fragment, the anchored one (or else the
        one with the most beads, the lowest label on a tie) carries it on; each other
        piece is new.  Beads of pieces that left the channel (inactive, bondless) are no
        pieces.  A new piece is logged as a ``fragment`` (``embolus`` true for a free
        piece of at least the embolus size, false for an anchored one) or, when free and
        smaller, as ``debris``.  So the log lists each embolus and each piece of debris
        once, when it forms; ``area`` is its size (beads' shares of the rest area).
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
                if f == keep:
                    continue
                data = dict(beads=int(frags.count[f]), area=float(frags.size[f]),
                            centroid=frags.centroid[f].tolist())
                if frags.debris[f]:
                    self.event(step, t, "debris", **data, broke_from=old)
                else:
                    self.event(step, t, "fragment", **data,
                               embolus=bool(frags.embolus[f]), broke_from=old)

    def annotate(self, **columns):
        """Add ``columns`` to the last step's diagnostics (what is measured outside the
        clot, from the flow: the transmitted load)."""
        if self.history:
            self.history[-1].update(columns)

    # ------------------------------------------------------------ reports
    def emboli(self):
        """The 'fragment' events of the emboli formed so far."""
        return [e for e in self.events if e["event"] == "fragment" and e["embolus"]]

    def debris(self):
        """The 'debris' events: free pieces smaller than the embolus size, formed so far."""
        return [e for e in self.events if e["event"] == "debris"]

    def first(self):
        """{'first_snap': ..., 'first_embolus': ..., 'first_debris': ...}: step, t and
        physical seconds of each, or None."""
        out = {}
        for key, hits in (("first_snap", [e for e in self.events if e["event"] == "snap"]),
                          ("first_embolus", self.emboli()),
                          ("first_debris", self.debris())):
            out[key] = ({"step": hits[0]["step"], "t": hits[0]["t"],
                         "t_phys_s": hits[0]["t_phys"]} if hits else None)
        return out

    def flush(self, out):
        """Append the diagnostics since the last flush to diagnostics.csv in ``out``
        (rank 0; before a checkpoint, which counts them there)."""
        self.table.flush(out)

    def write(self, out):
        """diagnostics.csv (one row a step: the rows since the last flush appended) and
        events.json (written then renamed)."""
        self.table.flush(out)
        write_text(out / "events.json", json.dumps(self.events, indent=1) + "\n")

    def arrays(self, history=True):
        """The event log as JSON bytes and, with ``history``, the diagnostics so far as
        one array with its column names (for the fields files)."""
        extra = {}
        if history and self.history:
            cols = list(self.history[0])
            extra["diagnostics"] = np.array([[r[k] for k in cols] for r in self.history],
                                            dtype=float)
            extra["diagnostics_columns"] = np.array(cols, dtype="S")
        extra["events_json"] = np.frombuffer(json.dumps(self.events).encode(), dtype=np.uint8)
        return extra

    def state(self):
        """The events, the counts and where the diagnostics stand in diagnostics.csv
        (``diagnostics``: :meth:`clot_petsc.io.rowfile.RowFile.state`; the rows are in
        the file once :meth:`flush` put them there)."""
        return {"events": self.events, "diagnostics": self.table.state(),
                "emboli_exited": self.emboli_exited, "debris_exited": self.debris_exited,
                "labels_prev": self.labels_prev}

    def set_state(self, st):
        """Continue from :meth:`state`'s dict; the diagnostics follow with
        :meth:`restore` (from the file).  A checkpoint that carried its diagnostics
        itself (``history``) gives them here, and the next flush writes diagnostics.csv
        whole."""
        self.events = list(st["events"])
        self._pending = st.get("diagnostics")
        self.table.set_rows(st["history"] if self._pending is None else [])
        self.emboli_exited = int(st["emboli_exited"])
        # (a checkpoint without the count holds no debris exits)
        self.debris_exited = int(st.get("debris_exited", 0))
        self.labels_prev = np.array(st["labels_prev"], dtype=np.int64)

    def restore(self, folder):
        """Read back the diagnostics that the state given to :meth:`set_state` counts in
        ``folder``'s diagnostics.csv (every rank; nothing written).

        Raises
        ------
        clot_petsc.io.rowfile.RowFileError
            Where the file does not hold them (one line).
        """
        if self._pending is not None:
            self.table.restore(folder, self._pending)
            self._pending = None
