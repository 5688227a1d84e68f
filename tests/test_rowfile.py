"""Per-step rows appended to their CSV file: the file is the one written whole at the end,
a checkpoint's state stays small, and a restore reads back exactly the rows counted."""
import json
import math

import pytest

from clot_petsc.io.atomic import write_csv
from clot_petsc.io.rowfile import RowFile, RowFileError


def rows(a, b, extra=False):
    """Rows a..b-1 with an int, floats (of every kind repr writes) and a NaN."""
    out = []
    for k in range(a, b):
        r = dict(step=k, t=k * 1e-3, x=(-1) ** k * math.pi * 10.0 ** (k % 40 - 20),
                 whole=float(k), odd=math.nan if k % 7 == 0 else 0.1 * k)
        if extra and k >= 12:
            r["late"] = k / 3
        out.append(r)
    return out


def whole(tmp_path, rs, name="whole.csv"):
    write_csv(tmp_path / name, rs)
    return (tmp_path / name).read_bytes()


def same_rows(a, b):
    return json.dumps(a) == json.dumps(b)   # (NaN equal, key order and types too)


def test_appending_gives_the_file_written_whole(tmp_path):
    f = RowFile("d.csv")
    for a, b in ((0, 5), (5, 6), (6, 6), (6, 20)):
        f.rows.extend(rows(a, b))
        f.flush(tmp_path)
        assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, f.rows)


def test_a_new_column_rewrites_the_file(tmp_path):
    f = RowFile("d.csv")
    all_rows = rows(0, 20, extra=True)
    f.rows.extend(all_rows[:10])
    f.flush(tmp_path)
    f.rows.extend(all_rows[10:])
    f.flush(tmp_path)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, all_rows)
    assert f.state()["columns"][-1] == "late"


def test_state_is_small_and_does_not_grow(tmp_path):
    f = RowFile("d.csv")
    f.rows.extend(rows(0, 10))
    f.flush(tmp_path)
    small = len(json.dumps(f.state()))
    f.rows.extend(rows(10, 5000))
    f.flush(tmp_path)
    st = f.state()
    assert st["rows"] == 5000 and same_rows(st["last"], f.rows[-1])
    assert len(json.dumps(st)) < small + 50


def test_restore_reads_the_rows_back_and_cuts_the_file(tmp_path):
    """Rows after the checkpoint's are dropped at the next flush; the rows read back are
    the rows written (types, NaN, every digit)."""
    f = RowFile("d.csv")
    f.rows.extend(rows(0, 30))
    f.flush(tmp_path)
    st = json.loads(json.dumps(f.state()))   # (as the checkpoint keeps it)
    f.rows.extend(rows(30, 45))
    f.flush(tmp_path)                        # rows written after the checkpoint
    g = RowFile("d.csv")
    g.restore(tmp_path, st)
    assert same_rows(g.rows, rows(0, 30))
    assert isinstance(g.rows[3]["step"], int) and isinstance(g.rows[3]["whole"], float)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 45))  # (read only)
    g.flush(tmp_path)                        # a restart with nothing left to step
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 30))
    g.rows.extend(rows(30, 40))
    g.flush(tmp_path)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 40))


def test_restore_before_a_new_column(tmp_path):
    """A checkpoint from before the file's header grew: the file is written again with
    the header of the rows up to the checkpoint."""
    f = RowFile("d.csv")
    all_rows = rows(0, 20, extra=True)
    f.rows.extend(all_rows[:10])
    f.flush(tmp_path)
    st = json.loads(json.dumps(f.state()))
    f.rows.extend(all_rows[10:])
    f.flush(tmp_path)
    g = RowFile("d.csv")
    g.restore(tmp_path, st)
    assert same_rows(g.rows, all_rows[:10])
    g.rows.extend(rows(10, 12))
    g.flush(tmp_path)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 12))


def test_restore_then_flush_into_another_folder_writes_it_whole(tmp_path):
    f = RowFile("d.csv")
    f.rows.extend(rows(0, 8))
    f.flush(tmp_path)
    g = RowFile("d.csv")
    g.restore(tmp_path, f.state())
    g.rows.extend(rows(8, 10))
    other = tmp_path / "other"
    other.mkdir()
    g.flush(other)
    assert (other / "d.csv").read_bytes() == whole(tmp_path, rows(0, 10))
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 8))


def test_rows_given_whole_are_written_whole(tmp_path):
    """The rows of a checkpoint that carried them itself replace whatever file is there."""
    (tmp_path / "d.csv").write_text("step\n1\n2\n3\n")
    f = RowFile("d.csv")
    f.set_rows(rows(0, 4))
    f.rows.extend(rows(4, 6))
    f.flush(tmp_path)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 6))


def test_a_file_that_lost_rows_is_written_whole(tmp_path):
    f = RowFile("d.csv")
    f.rows.extend(rows(0, 8))
    f.flush(tmp_path)
    (tmp_path / "d.csv").unlink()
    f.rows.extend(rows(8, 9))
    f.flush(tmp_path)
    assert (tmp_path / "d.csv").read_bytes() == whole(tmp_path, rows(0, 9))


@pytest.mark.parametrize("damage, needle", [
    (lambda p: p.unlink(), "No such file or directory"),
    (lambda p: p.write_bytes(b"".join(p.read_bytes().splitlines(True)[:7])),
     "holds 6 complete rows, fewer than the 10"),
    (lambda p: p.write_bytes(p.read_bytes()[:-3]), "holds 9 complete rows, fewer than the 10"),
    (lambda p: p.write_bytes(p.read_bytes().replace(b"step,", b"stop,", 1)),
     "has other columns than its checkpoint's"),
    (lambda p: p.write_bytes(p.read_bytes().replace(b"\r\n9,", b"\r\n8,")),
     "row 10 differs from the checkpoint's last row"),
])
def test_restore_refuses_a_file_without_the_rows(tmp_path, damage, needle):
    f = RowFile("d.csv")
    f.rows.extend(rows(0, 10))
    f.flush(tmp_path)
    st = f.state()
    damage(tmp_path / "d.csv")
    with pytest.raises(RowFileError) as e:
        RowFile("d.csv").restore(tmp_path, st)
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and str(tmp_path / "d.csv") in msg, msg


def test_no_rows_no_file(tmp_path):
    f = RowFile("d.csv")
    f.flush(tmp_path)
    assert not (tmp_path / "d.csv").exists()
    f.restore(tmp_path, f.state())
    assert f.rows == []


def test_the_plots_read_a_column_a_restart_added_as_nan(tmp_path):
    # a restart from an older version's checkpoint appends rows with a column its
    # earlier rows lack: their cells stay empty, and the figures read them as NaN
    import numpy as np
    from clot_petsc.io.plots import _read_csv
    p = tmp_path / "diagnostics.csv"
    p.write_text("step,force_x,force_corrections\n1,0.5\n2,0.25,\n3,0.125,1\n")
    d = _read_csv(p)
    np.testing.assert_array_equal(d["step"], [1, 2, 3])
    assert np.isnan(d["force_corrections"][:2]).all() and d["force_corrections"][2] == 1
