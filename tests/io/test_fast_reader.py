"""The recording reader's fast path (pyarrow) reads what the strict reader reads, the same.

``read_recording`` hands a plainly well-formed file to pyarrow and anything else to the
strict reader (whose messages name the row and column; tests/io/test_bad_input.py).  The
fast path must never accept a file the strict reader refuses, nor read a number
differently: checked on generated files with every awkward cell the formats allow, and on
a long written recording bit for bit."""
import random

import numpy as np
import pyarrow as pa
import pytest

from limbkin.errors import InputError
from limbkin.io import csvfiles as C
from limbkin.io import read_recording, write_recording

CELLS = ["1.5", " 2.25", "-3e-2", "", "nan", "NaN", "NA", "n/a", "N/A", "nAn", "inf", "x", "1e400",
         '"4.5"', '""', "0.1234567891", "12345678.9", "1_0", "NA ", " ", "+.5", "-0", "1.", "7"]


def _random_file(rng: random.Random) -> str:
    cols = ["time", "a_x", "a_y"] + (["extra"] if rng.random() < 0.3 else [])
    if rng.random() < 0.1:
        cols = cols[::-1]
    lines, t = [",".join(cols)], 0.0
    for _ in range(rng.randint(1, 6)):
        row = []
        for c in cols:
            if c == "time":
                t += rng.choice([0.02, 0.02, 0.02, -0.01])
                row.append(rng.choice([f"{t:.2f}"] * 8 + ["", "x"]))
            elif c == "extra":
                row.append(rng.choice(["label", "1", "é", ""]))
            else:
                row.append(rng.choice(CELLS))
        if rng.random() < 0.03:
            row = row[:-1]
        lines.append(",".join(row))
        if rng.random() < 0.05:
            lines.append(rng.choice(["", "  "]))
    return "\n".join(lines) + rng.choice(["\n", "", "\r\n"])


def test_the_fast_path_reads_only_what_the_strict_reader_reads_and_the_same(tmp_path):
    rng = random.Random(0)
    fast_read = strict_only = refused = 0
    for k in range(1500):
        path = tmp_path / f"r{k}.csv"
        path.write_text(_random_file(rng), encoding="utf-8", newline="")
        try:
            strict = C._strict_recording(path, ["a_x", "a_y"])
        except InputError:
            strict = None
        fast = C._fast_recording(path, ["a_x", "a_y"])
        if fast is None:
            strict_only += strict is not None
            refused += strict is None
            continue
        assert strict is not None, path.read_text()
        np.testing.assert_array_equal(fast[1], strict[0])
        np.testing.assert_array_equal(fast[2], strict[1])
        assert fast[0] == strict[2]
        fast_read += 1
    # every kind occurs: read fast, left to the strict reader, refused
    assert fast_read > 100 and strict_only > 50 and refused > 500, (fast_read, strict_only, refused)


def test_a_long_written_recording_is_read_fast_bit_for_bit_and_in_little_memory(tmp_path):
    import tracemalloc

    n = 50_000
    rng = np.random.default_rng(1)
    ch = ["acc21_x", "acc21_y", "acc22_x", "acc22_y"]
    Z = rng.normal(0.0, 5.0, (n, 4))
    Z[rng.random((n, 4)) < 0.01] = np.nan
    path = tmp_path / "long.csv"
    write_recording(path, 1.7e9 + np.arange(n) * 0.02, Z, ch)   # UNIX time stamps
    pool = pa.default_memory_pool()
    tracemalloc.start()
    fast = C._fast_recording(path, ch)
    python_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert fast is not None
    t, Zs, header = C._strict_recording(path, ch)
    np.testing.assert_array_equal(fast[1], t)
    np.testing.assert_array_equal(fast[2], Zs)
    # the numbers only: 5 columns of 8 bytes, twice (Arrow's and NumPy's), and a margin;
    # the strict reader holds some 700 bytes of text per sample
    assert python_peak / n < 120 and pool.max_memory() / n < 200, (python_peak / n, pool.max_memory() / n)
    rt, rZ = read_recording(path, ch, warn=lambda msg: None)
    np.testing.assert_array_equal(rZ, Zs)


@pytest.mark.parametrize("text, expect", [
    ("time,a_x,a_y\n0,1,2\n0.02,1,inf\n", "row 3, column 'a_y': expected a finite number"),
    ("time,a_x,a_y,a_x\n0,1,2,3\n", "column 'a_x' appears more than once"),
    ("time,a_x,a_y\n0,1,2\n0.02,1\n", "row 3: 2 cells"),
    ("time,a_x,a_y\n0,1,2\n0,1,2\n", "row 3, column 'time': time must increase"),
])
def test_what_the_fast_path_leaves_gets_the_strict_readers_message(tmp_path, text, expect):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert C._fast_recording(path, ["a_x", "a_y"]) is None
    with pytest.raises(InputError, match=expect):
        read_recording(path, ["a_x", "a_y"])
