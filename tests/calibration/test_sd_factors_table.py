"""Writing the sd-factor table: a fit merges into the file as it is when it writes, not into
the copy it read minutes earlier, and concurrent writers lose no row."""
import multiprocessing as mp
import time

import pytest

from limbkin.calibration import sd_factors
from limbkin.errors import InputError


def keep_header(lines):
    return lines + ["one more fit"]


def test_a_writer_keeps_the_rows_written_since_it_read_the_table(tmp_path):
    t = tmp_path / "t.toml"
    t.write_text(sd_factors.format_table({"human": {"rbpf": (1.5,) * 6}}, ["first fit"]))
    assert sd_factors.table(t) == {"human": {"rbpf": (1.5,) * 6}}     # cached from now on
    # another process writes a row meanwhile (its fit finished first)
    t.write_text(sd_factors.format_table(
        {"human": {"rbpf": (1.5,) * 6, "lag-smoother": (2.0,) * 6}}, ["first fit", "second fit"]))
    written = sd_factors.update({"human": {"map-smoother": [3.0] * 6},
                                 "human-adl": {"rbpf": [4.0] * 6}}, keep_header, t)
    want = {"human": {"rbpf": (1.5,) * 6, "lag-smoother": (2.0,) * 6, "map-smoother": (3.0,) * 6},
            "human-adl": {"rbpf": (4.0,) * 6}}
    assert sd_factors.read(t) == written == want
    assert sd_factors.table(t) == want                   # the cache was dropped
    assert sd_factors.header_lines(t.read_text()) == ["first fit", "second fit", "one more fit"]
    # the writer's own rows replace theirs; nothing but the table is left in the folder
    sd_factors.update({"human": {"rbpf": [1.0] * 6}}, lambda h: h, t)
    assert sd_factors.read(t)["human"]["rbpf"] == (1.0,) * 6
    assert [p.name for p in tmp_path.iterdir()] == ["t.toml"]


def test_a_bad_factor_names_the_row_and_leaves_the_file_alone(tmp_path):
    t = tmp_path / "t.toml"
    t.write_text(sd_factors.format_table({"human": {"rbpf": (1.5,) * 6}}, ["first fit"]))
    before = t.read_text()
    with pytest.raises(InputError, match="human lag-smoother: expected 6 positive"):
        sd_factors.update({"human": {"lag-smoother": [1.0, -1.0, 1, 1, 1, 1]}}, keep_header, t)
    assert t.read_text() == before


def _slow_header(lines):
    time.sleep(0.005)           # a window between the read and the write
    return lines


def _write_many(path, first, count, barrier):
    barrier.wait()
    for k in range(first, first + count):
        sd_factors.update({"human": {f"m{k}": [1.0 + k / 100] * 6}}, _slow_header, path)


def test_concurrent_writers_lose_no_row(tmp_path):
    """Two processes each write 25 rows, started together and interleaved: each read-merge-write happens under
    the folder's lock, so all 50 are in the table at the end (without the lock a writer
    renames its copy over one that the other wrote after it read)."""
    t = tmp_path / "t.toml"
    t.write_text(sd_factors.format_table({"human": {"rbpf": (1.5,) * 6}}, ["first fit"]))
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(2)
    procs = [ctx.Process(target=_write_many, args=(t, first, 25, barrier)) for first in (0, 100)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    rows = sd_factors.read(t)["human"]
    assert set(rows) == {"rbpf"} | {f"m{k}" for k in (*range(25), *range(100, 125))}
    assert rows["m107"] == (2.07,) * 6
