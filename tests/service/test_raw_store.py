"""The hub's raw store (limbkin.service.store, packed since format 2): the samples read back are the ones
published, bit for bit (missing readings and the seqs that never came included), every
answer recomputes from them bit-identically, the store is compact (below the samples'
uncompressed float64 size; format 1 was not), each seq is stored once, and a format-1
store is migrated."""
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.model import LimbModel
from limbkin.service import store as hubstore
from limbkin.service.config import WearerConfig
from limbkin.service.replay import messages
from limbkin.service.store import Store
from limbkin.service.wearer import WearerPipeline
from limbkin.simulate import simulate

from .broker import have_mosquitto
from .test_service import Device, broker, hub_toml, n_stored, start_service, stop, wait_for  # noqa: F401

I2A = LimbModel.preset("I2A")


def bits(a):
    return np.ascontiguousarray(a, np.float64).view("<u8")


def table_bytes(path, table):
    """Bytes of the pages ``table`` and its indexes occupy (SQLite's dbstat)."""
    db = sqlite3.connect(path)
    idx = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='index' AND tbl_name=?",
                                    (table,))]
    q = ",".join("?" * (1 + len(idx)))
    out = db.execute(f"SELECT sum(pgsize) FROM dbstat WHERE name IN ({q})", (table, *idx)).fetchone()[0]
    db.close()
    return out


def write_format_1(folder, home, wearer, seq, t, Z, channels):
    """A store as limbkin wrote it before format 2 (one raw row per sample)."""
    folder.mkdir(parents=True)
    db = sqlite3.connect(folder / "hub.db", isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.executescript(hubstore.SCHEMA_V1)
    db.execute("BEGIN")
    db.execute("INSERT INTO meta VALUES (?, ?, ?)", (home, wearer, ",".join(channels)))
    db.executemany("INSERT INTO raw VALUES (?, ?, ?, ?, ?)",
                   [(home, wearer, int(s), float(ti), np.asarray(z, "<f8").tobytes())
                    for s, ti, z in zip(seq, t, Z)])
    db.execute("COMMIT")
    return db


@pytest.mark.skipif(not have_mosquitto(), reason="mosquitto not installed")
def test_the_raw_store_is_bit_exact_recomputable_and_compact(tmp_path, broker):  # noqa: F811
    r = simulate(I2A, 60.0, 50.0, 5, motion="reaching")
    Z = r.Z.copy()
    Z[np.random.default_rng(1).random(Z.shape) < 0.02] = np.nan      # readings sent as null
    msgs = [p for _, p in messages(r.time, Z, I2A.channels, 10)]
    order = [0, 2, 1, 1, 3] + list(range(4, len(msgs)))                # a swap, a duplicate
    order.remove(30)                                                    # seq 300-309 never come
    svc = start_service(hub_toml(tmp_path, broker.port, window=20))
    try:
        dev = Device(broker.port).wait_online()
        for i in order:
            dev.send(msgs[i])
        wait_for(lambda: n_stored(tmp_path) == len(r.time), what="every seq answered")
        dev.close()
    finally:
        rc, err = stop(svc)                  # a clean stop packs the last samples too
    assert rc == 0, err
    s = Store(tmp_path / "store", create=False)
    seq, t, got = s.raw_since("home1", "w1", -(2**62))
    want = np.setdiff1d(np.arange(len(r.time)), np.arange(300, 310))
    assert seq.tolist() == want.tolist()                                # each once, in order
    np.testing.assert_array_equal(bits(t), bits(r.time[want]))
    np.testing.assert_array_equal(bits(got), bits(Z[want]))           # NaN where null was sent
    raw = s.raw_table("home1", "w1")
    np.testing.assert_array_equal(bits(raw.to_numpy()), bits(np.column_stack([r.time, Z])[want]))
    assert s.raw_since("home1", "w1", 1234)[0][0] == 1234             # from inside a block
    # every answer recomputes bit-identically from the raw store (the seqs in order)
    pipe = WearerPipeline(WearerConfig("home1", "w1", "I2A", "online", method="c-ekf", reorder_window=20))
    pipe.accept(seq, t, got)
    again = pipe.release(final=True)
    ans = s.answer_table("home1", "w1")
    assert [q for q, _ in again] == ans["seq"].tolist()
    np.testing.assert_array_equal(np.array([a.estimate.mean for _, a in again]),
                                  ans[["phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]].to_numpy())
    np.testing.assert_array_equal([a.flags for _, a in again], ans["flags"])
    n_blocks = s.db.execute("SELECT count(*) FROM raw").fetchone()[0]
    s.close()
    # compact: under the uncompressed float64 size of time + channels; format 1 was over it
    bound = 8 * (1 + len(I2A.channels))
    per_sample = table_bytes(tmp_path / "store" / "hub.db", "raw") / len(want)
    assert per_sample < bound, (per_sample, n_blocks)
    old = write_format_1(tmp_path / "v1", "home1", "w1", seq, t, got, I2A.channels)
    old.close()
    assert table_bytes(tmp_path / "v1" / "hub.db", "raw") / len(want) > bound


def test_each_seq_is_stored_once_across_blocks_and_packing(tmp_path):
    s = Store(tmp_path / "s")
    s.set_channels("h", "w", I2A.channels)
    rng = np.random.default_rng(2)
    t = np.arange(3000) * 0.02
    Z = rng.normal(size=(3000, 4))

    def rows(seqs):
        return [(q, t[q], Z[q]) for q in seqs]

    s.begin()
    assert s.add_raw("h", "w", rows([5, 3, 4, 4])) == 3               # any order, a repeat
    assert s.add_raw("h", "w", rows(range(0, 8))) == 5                # 0-2 and 5-7 are new
    assert s.add_raw("h", "w", rows(range(10, 1500))) == 1490         # 8, 9 never come
    s.save_checkpoint("h", "w", 1500, b"state")                       # packs 0-1499
    s.commit()
    assert s.db.execute("SELECT count(*) FROM raw").fetchone()[0] == 2      # 0-7, 10-1499
    s.begin()
    assert s.add_raw("h", "w", rows([7, 8, 700, 1499, 1500])) == 2    # 8 and 1500 only
    s.commit()
    seq, tt, zz = s.raw_since("h", "w", 6)
    want = [6, 7, 8, *range(10, 1501)]
    assert seq.tolist() == want
    np.testing.assert_array_equal(bits(tt), bits(t[want]))
    np.testing.assert_array_equal(bits(zz), bits(Z[want]))
    assert s.checkpoint("h", "w") == (1500, b"state")
    s.close()
    again = Store(tmp_path / "s", create=False)                       # a restart
    again.begin()
    assert again.add_raw("h", "w", rows(range(1490, 1510))) == 9
    again.commit()
    assert len(again.raw_table("h", "w")) == 1510 - 1
    again.close()


def test_a_format_1_store_is_migrated_and_an_unknown_one_refused(tmp_path):
    r = simulate(I2A, 10.0, 50.0, 6, motion="reaching")
    Z = r.Z.copy()
    Z[7, 2] = np.nan
    seq = np.r_[np.arange(0, 200), np.arange(230, len(r.time))]
    db = write_format_1(tmp_path / "old", "home1", "w1", seq, r.time[seq], Z[seq], I2A.channels)
    x = np.arange(6.0).tobytes()
    db.execute("BEGIN")
    db.executemany("INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   [("home1", "w1", q, 0.02 * q, x, x, 0, 1, None if q % 2 else 0.5) for q in range(300)])
    db.execute("INSERT INTO checkpoints VALUES ('home1', 'w1', 300, X'0102')")
    db.execute("INSERT INTO answers VALUES ('home2', 'w9', 0, 0.0, ?, ?, 0, 0, NULL)", (x, x))
    db.execute("COMMIT")
    db.close()
    s = Store(tmp_path / "old", create=False)
    got = s.raw_table("home1", "w1")
    np.testing.assert_array_equal(bits(got.to_numpy()), bits(np.column_stack([r.time, Z])[seq]))
    assert list(got.columns) == ["time", *I2A.channels]
    ans = s.answer_table("home1", "w1")
    assert ans["seq"].tolist() == list(range(300)) and (ans["flags"] == 1).all()
    assert np.isnan(ans["nis"][1]) and ans["nis"][0] == 0.5
    assert s.checkpoint("home1", "w1") == (300, b"\x01\x02")
    assert [tuple(w) for w in s.wearers()] == [("home1", "w1"), ("home2", "w9")]
    tables = {r[0] for r in s.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert tables == {"wearers", "raw", "answers", "checkpoints"}
    assert s.db.execute("PRAGMA user_version").fetchone()[0] == hubstore.FORMAT
    s.close()
    # the command line reads a migrated store as any other
    p = subprocess.run([sys.executable, "-m", "limbkin", "store", "export", str(tmp_path / "old"),
                        "--home", "home1", "--wearer", "w1", "--raw", "-o", str(tmp_path / "raw.csv")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    # a format this limbkin does not know: one error naming the file
    (tmp_path / "future").mkdir()
    db = sqlite3.connect(tmp_path / "future" / "hub.db")
    db.execute("PRAGMA user_version = 7")
    db.execute("CREATE TABLE blocks (x)")
    db.commit()
    db.close()
    with pytest.raises(InputError, match=r"future/hub\.db: not a store this limbkin can read \(format 7"):
        Store(tmp_path / "future", create=False)
