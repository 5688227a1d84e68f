"""Files written whole or not at all: write a temporary file, then rename it.

A run or sweep killed mid-write leaves the old file (or none), never half of one, so a
resubmitted job can trust every table it finds.  A write that fails (a full disk, a
folder made read-only under a running job) removes its temporary file and raises
:class:`OutputError`, whose message is one line naming the file and the reason.

Most files are written by rank 0 alone while the other ranks wait; :func:`on_rank0`
runs such a write and tells every rank how it went, so that a full disk ends every rank
alike with the same one line instead of one rank raising while the others wait in the
next collective call until mpiexec kills them.
"""
from __future__ import annotations

import contextlib
import csv
import os
from pathlib import Path


class OutputError(RuntimeError):
    """A results file could not be written (full disk, no permission, ...).

    The message is one line: the file and the operating system's reason.  The command
    line turns it into ``clot_petsc: cannot write: ...`` and exit status 1.
    """


def describe(path, exc):
    """One line for a failed write of ``path``: the reason without the traceback.

    Parameters
    ----------
    path : str or Path
    exc : BaseException

    Returns
    -------
    str
    """
    if isinstance(exc, OutputError):
        return str(exc)
    text = str(exc)
    reason = getattr(exc, "strerror", None) or (text.splitlines()[0] if text
                                                 else type(exc).__name__)
    # h5py reports a full disk as "Unable to ... (file write failed: ... errno = 28 ...)"
    if "errno = 28" in text or getattr(exc, "errno", None) == 28:
        reason = "No space left on device"
    return f"{path}: {reason}"


def remove_quietly(path):
    """Delete ``path`` if it exists; a failure to delete is ignored (best effort)."""
    with contextlib.suppress(OSError):
        os.unlink(path)


@contextlib.contextmanager
def temporary(path):
    """Yield ``PATH.tmp``; rename it to ``path`` when the block ends normally, delete it
    and raise :class:`OutputError` when the block raises.

    Parameters
    ----------
    path : str or Path

    Yields
    ------
    pathlib.Path
        The temporary file to write.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except Exception as exc:
        remove_quietly(tmp)
        raise OutputError(describe(path, exc)) from exc


def write_text(path, text):
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    with temporary(path) as tmp:
        tmp.write_text(text)


def write_bytes(path, data):
    """Write ``data`` (bytes-like) to ``path`` through a temporary file and a rename."""
    with temporary(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def write_hdf5(path, fill):
    """Write an HDF5 file made by ``fill(h5py.File)`` to ``path``, whole or not at all.

    The file is built in memory and then written with plain file I/O: the HDF5 library
    does not recover from a failed write (on a full disk it keeps retrying its cached
    metadata, prints a flood of errors and can crash the process), while a plain write
    fails with one OSError that :func:`temporary` cleans up after.

    Parameters
    ----------
    path : str or Path
    fill : callable
        ``fill(f)`` creates the datasets and attributes of the open file ``f``.
    """
    import io

    import h5py
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        fill(f)
    write_bytes(path, buf.getbuffer())


def write_csv(path, rows, fieldnames=None):
    """A list of dicts as CSV (columns: ``fieldnames``, default every key of the rows in
    the order they first appear; a row without a column leaves it empty -- rows restored
    from a run that recorded fewer columns)."""
    if fieldnames is None:
        fieldnames = list(dict.fromkeys(k for r in rows for k in r))
    with temporary(path) as tmp:
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(fieldnames))
            w.writeheader()
            w.writerows(rows)


def agree(comm, error):
    """Make a failure on some ranks a failure on all: every rank raises the same
    :class:`OutputError` if any rank's ``error`` is not None (collective).

    Parameters
    ----------
    comm : mpi4py communicator or None
        None (or one rank) raises ``error`` as it is.
    error : str or None
        This rank's failure, one line, or None.
    """
    if comm is not None and comm.Get_size() > 1:
        errors = [e for e in comm.allgather(error) if e]
        error = errors[0] if errors else None
    if error:
        raise OutputError(error)


def on_rank0(comm, write, *args, **kwargs):
    """Call ``write(*args, **kwargs)`` on rank 0 of ``comm``; every rank returns once it
    is done, or every rank raises :class:`OutputError` if it failed (collective).

    Parameters
    ----------
    comm : mpi4py communicator or None
        None for a process of its own.
    write : callable

    Returns
    -------
    object
        What ``write`` returned on rank 0; None elsewhere.
    """
    rank = 0 if comm is None else comm.Get_rank()
    result, error = None, None
    if rank == 0:
        try:
            result = write(*args, **kwargs)
        except OutputError as exc:
            error = str(exc)
        except OSError as exc:
            error = describe(getattr(exc, "filename", None) or "results", exc)
    if comm is not None and comm.Get_size() > 1:
        error = comm.bcast(error, root=0)
    if error:
        raise OutputError(error)
    return result
