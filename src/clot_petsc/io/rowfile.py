"""Per-step rows that a run keeps in memory and in a CSV file that grows by appending.

A body's per-step diagnostics only grow.  A checkpoint that carried them all would take a
time and a size proportional to the steps done, and a run checkpointed every k steps
would pay for them about steps^2 / (2 k) times over.  Instead, just before each
checkpoint the rows since the last one are appended to the CSV file in the results
folder (:meth:`RowFile.flush`), and the checkpoint keeps only how many rows the file
holds then, its header and the last row (:meth:`RowFile.state`): a few hundred bytes
however long the run.  A restart reads the rows back from the file
(:meth:`RowFile.restore`) and, at its first write into that folder, cuts the file back to
the checkpoint's rows (so a restart from an earlier checkpoint drops the rows of the
steps after it) and appends from there.

The file is, byte for byte, the one :func:`clot_petsc.io.atomic.write_csv` writes of all
the rows at once: the header lists every column in the order it first appeared, and a
row without a column leaves it empty.  Rows that bring a column the header lacks have the
whole file written again, through a temporary file.  Numbers are written as Python's
``repr``, which reads back as the same number, so the rows read back are the rows that
were written (a restart continues bit for bit).

Between checkpoints the file holds the rows up to the last one: a run killed there
leaves a readable file, which the next restart cuts back to its checkpoint's rows (a
kill during an append can leave half a row at its end, which the cut removes too).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import os
from pathlib import Path

from .atomic import OutputError, describe, remove_quietly, temporary

#: rows per piece of text handed to the file at once (bounds the text held in memory)
CHUNK = 1000


class RowFileError(ValueError):
    """A record file that does not hold what a checkpoint counts in it (one line)."""


def header(columns, rows):
    """``columns``, then the keys of ``rows`` that it lacks, in the order they first
    appear.

    Parameters
    ----------
    columns : list of str
    rows : iterable of dict

    Returns
    -------
    list of str
    """
    return list(dict.fromkeys([*columns, *(k for r in rows for k in r)]))


def _write_rows(f, columns, rows, with_header):
    """Write ``rows`` as CSV to the binary file ``f`` (as ``csv.DictWriter`` writes them:
    ``\\r\\n`` line ends, missing values empty); returns the bytes written."""
    n = 0
    for i in range(0, max(len(rows), 1), CHUNK):
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=columns)
        if with_header and i == 0:
            w.writeheader()
        w.writerows(rows[i:i + CHUNK])
        data = buf.getvalue().encode()
        f.write(data)
        n += len(data)
    return n


def _value(text):
    """A CSV cell as the number it was written from (an int, a float, a bool).

    ``str`` of an int has only digits and a sign, ``repr`` of a float never so (it has
    a point, an exponent, ``nan`` or ``inf``): the test keeps the two apart without an
    exception for every float.
    """
    if text.lstrip("-").isdigit():
        with contextlib.suppress(ValueError):
            return int(text)
    with contextlib.suppress(ValueError):
        return float(text)
    return {"True": True, "False": False}.get(text, text)


def _same(a, b):
    """Whether two rows hold the same values (NaN equal to NaN, key order aside)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class RowFile:
    """Rows of per-step numbers, one dict a step, and the CSV file that keeps them.

    Parameters
    ----------
    name : str
        The file's name in the results folder (``diagnostics.csv``).

    Attributes
    ----------
    rows : list of dict
        Every row of the run so far (those read back on a restart too).
    """

    def __init__(self, name):
        self.name = name
        self.rows = []
        self._columns = []    # the file's header, as far as rows[:_written] go
        self._folder = None   # the folder whose file holds rows[:_written]
        self._written = 0
        self._size = None     # bytes of the header and rows[:_written]; None: write whole

    # ------------------------------------------------------------ writing (rank 0)
    def flush(self, out):
        """Bring ``out/NAME`` up to the rows so far (rank 0 only).

        Into the folder of the last flush (or of the restore) the new rows are appended,
        after cutting the file back to the rows it was known to hold; into another
        folder, or where the new rows bring a column, the file is written whole (through
        a temporary file).  No rows: no file.

        Parameters
        ----------
        out : str or Path
            The results folder.

        Raises
        ------
        OutputError
            If the file could not be written (one line); an append that failed is cut
            back to the rows before it.
        """
        path = Path(out) / self.name
        folder = os.path.realpath(out)
        if not self.rows:
            if self._folder == folder:   # (restored at no rows: later rows are void)
                remove_quietly(path)
            return
        new = self.rows[self._written:]
        cols = header(self._columns, new)
        if not (self._folder == folder and cols == self._columns and self._size is not None
                and self._append(path, cols, new)):
            with temporary(path) as tmp, open(tmp, "wb") as f:
                self._size = _write_rows(f, cols, self.rows, with_header=True)
        self._folder, self._written, self._columns = folder, len(self.rows), cols

    def _append(self, path, cols, new):
        """Cut ``path`` to ``_size`` bytes and append ``new``; False where the file is
        gone or shorter than that (then it is written whole)."""
        try:
            f = open(path, "r+b")
        except FileNotFoundError:
            return False
        except OSError as exc:
            raise OutputError(describe(path, exc)) from exc
        with f:
            try:
                if os.fstat(f.fileno()).st_size < self._size:
                    return False
                f.seek(self._size)
                f.truncate()
                n = _write_rows(f, cols, new, with_header=False)
                f.flush()
            except OSError as exc:
                with contextlib.suppress(OSError):
                    f.truncate(self._size)
                raise OutputError(describe(path, exc)) from exc
        self._size += n
        return True

    # ------------------------------------------------------------ checkpoints
    def state(self):
        """What a checkpoint keeps: the file's name, the number of rows, their header
        and the last row (a JSON-able dict whose size does not grow with the rows).

        The rows themselves are in the file once :meth:`flush` wrote them there; a
        checkpoint is written after a flush.
        """
        return {"name": self.name, "rows": len(self.rows),
                "columns": header(self._columns, self.rows[self._written:]),
                "last": self.rows[-1] if self.rows else None}

    def set_rows(self, rows):
        """Take ``rows`` (a checkpoint that carried them itself); the next flush writes
        the file whole."""
        self.rows = list(rows)
        self._columns, self._folder, self._written, self._size = [], None, 0, None

    def restore(self, folder, st):
        """Read back the rows that :meth:`state`'s dict ``st`` counts from
        ``folder/NAME`` (every rank; nothing is written here).

        Parameters
        ----------
        folder : str or Path
            Where the checkpoint was written (its file is there).
        st : dict
            :meth:`state`'s dict, from the checkpoint.

        Raises
        ------
        RowFileError
            One line, where the file is missing or unreadable, holds fewer rows than
            ``st`` counts, or holds other rows (another header, another last row).
        """
        n, cols, last = int(st["rows"]), list(st["columns"]), st.get("last")
        path = Path(folder) / self.name
        rows, size, head = [], None, cols
        if n > 0:
            try:
                with open(path, "rb") as f:
                    rows, size, head = self._read(f, path, n, cols)
            except OSError as exc:
                raise RowFileError(
                    f"{describe(path, exc)}; its checkpoint counts {n} rows in it: restore "
                    "the file, or start the run again") from None
            if last is not None and not _same(rows[-1], last):
                raise RowFileError(
                    f"{path} does not hold the rows its checkpoint counts (row {n} differs "
                    "from the checkpoint's last row): the file is of another run or was "
                    "changed; restore it, or start the run again")
        self.rows = rows
        self._columns, self._folder, self._written = cols, os.path.realpath(folder), n
        # (a file whose header grew after the checkpoint is written whole at the next
        # flush, with the header of the rows then)
        self._size = size if head == cols else None

    @staticmethod
    def _read(f, path, n, cols):
        """The first ``n`` rows of the open file ``f``, the bytes up to their end, and
        its header."""
        line = f.readline()
        head = next(csv.reader([line.decode(errors="replace")]), [])
        if not line.endswith(b"\n") or head[:len(cols)] != cols:
            raise RowFileError(f"{path} has other columns than its checkpoint's ("
                               f"{', '.join(head[:3])}, ... against {', '.join(cols[:3])}, "
                               "...): the file is of another run; restore it, or start the "
                               "run again")
        size, rows, ends = len(line), [], []

        def lines():
            """The next n lines, each whole (ending in a newline), their sizes kept."""
            for _ in range(n):
                line = f.readline()
                if not line.endswith(b"\n"):
                    return
                ends.append(len(line))
                yield line.decode(errors="replace")
        # (numbers hold no newline, so each row is one line of the file)
        for cells in csv.reader(lines()):
            if len(cells) != len(head):
                break
            rows.append({k: _value(v) for k, v in zip(head, cells) if v != ""})
        if len(rows) < n:
            raise RowFileError(
                f"{path} holds {len(rows)} complete rows, fewer than the {n} its "
                "checkpoint counts (the rows of the steps in between are lost): "
                "restore the file, or start the run again")
        return rows, size + sum(ends), head
