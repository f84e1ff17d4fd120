"""The hub's embedded store: one SQLite database (``hub.db`` in the store folder) in WAL
mode.

Why SQLite: it is in Python's standard library (nothing to install on a hub), a whole
message's work — its raw samples, the answers that became final and, every few seconds,
the wearer's checkpoint — commits in one transaction, so a ``kill -9`` leaves either all
of it or none; WAL lets ``limbkin store export`` read while the service writes; and the
store is one file to back up (``sqlite3 hub.db ".backup copy.db"``).

Format 3 (``PRAGMA user_version = 3``), tables:

* ``wearers``: one row per wearer: ``wid`` (the integer the other tables use instead of
  repeating the home and wearer names), ``home``, ``wearer``, ``channels`` (the layout's
  channel names, comma-separated, in the order of the raw blocks' columns) and ``packed``
  (the raw samples below this seq are packed; see below);
* ``raw``: every sample accepted, exactly once per seq, in *blocks*: ``(wid, seq, n,
  data)`` holds the samples ``seq .. seq + n - 1`` (a contiguous run of the device's
  counter; the seqs the service never received are not stored, they are the gaps between
  blocks).  ``data`` is the block's ``n x (1 + m)`` float64 array (time, then the ``m``
  channels; a missing reading is NaN), in one of two codes named by its first byte.
  0, plain: the array's little-endian bytes, row after row.  1, packed: each column's
  values as their 64-bit patterns, differenced along the column (modulo 2^64), the bytes
  of the whole array regrouped by byte position ("shuffle": the sign and exponent bytes,
  which barely change, end up together), then zlib.  Decoding inverts each step exactly,
  so the samples read back are bit-identical to those received (NaN included) and every
  answer can be recomputed bit-identically.  Each message writes its new samples plain,
  one block per contiguous run (a message's 10 samples are too few for zlib to pay: its
  set-up alone costs more); at a checkpoint, once ``PACK`` or more samples below its seq
  sit in plain blocks, they are packed into one block per contiguous run (at most
  ``PACK_MAX`` samples each), and the clean shutdown's checkpoint packs whatever sits
  there.  Below a checkpoint's seq nothing more is accepted (older seqs are duplicates to
  the pipeline), so packing never waits on a late sample; and it only merges blocks that
  touch, so it is correct whatever comes;
* ``answers``: each sample's answer, exactly once per seq, one row per sample: ``time``,
  ``x`` and ``sd`` (the 6 states and their sds as float64 bytes), ``n_missing``,
  ``flags``, ``nis`` (NULL when not finite), ``fallback`` (1: the answer is not the
  wearer's own method's: the service was behind and had switched it to its
  ``fallback_method``, :mod:`limbkin.service.wearer`; 0 otherwise);
* ``checkpoints``: the wearer's pipeline state (its stream's snapshot, the reorder buffer,
  the next seq) and the seq it was taken at.

Size (``benchmarks/hub.py``; I2A: time and 4 channels at 50 Hz, 4.32 M samples a
wearer-day; the pages each table occupies): the raw samples 29 bytes a sample, 118 MiB a
wearer-day (the packed blocks' data is 27 of them, against 40 uncompressed: the simulated
readings' low mantissa bits are noise, which no lossless code removes, while time
compresses to a quarter of a byte; readings quantised to a 16-bit sensor's counts pack to
23 bytes instead of 27); the answers 142 bytes a sample, 587 MiB a wearer-day (96 bytes
of it the states and sds; one row per sample, so that each seq's answer is stored once
and read by time); about 0.7 GiB a wearer-day in all.  Format 1 took 67 and 153 bytes a
sample (276 + 628 MiB a wearer-day).  The write path (begin, raw samples, answers,
checkpoint, commit) costs 35 to 50 microseconds a sample on a busy 2-core machine, as
format 1's did: the commit and the answers' rows are most of it, packing about 2.

Earlier formats are migrated in place when such a store is opened (by the service or
``limbkin store export``), in one transaction: a crash during it leaves the store as it
was.  Format 2 (no ``fallback`` column) gains the column, 0 for every answer stored, at
no cost (SQLite adds a column with a default without rewriting a row).  Format 1
(limbkin before format 2: ``raw`` with one row per sample keyed by home and wearer names,
no ``user_version``) is rewritten: about 5 microseconds a sample (25 s a wearer-day).
The file does not shrink by itself (SQLite reuses the freed pages); ``sqlite3 hub.db
VACUUM`` with the service stopped shrinks it.  A store of a format this limbkin does not
know is refused with an error naming the file.
"""
from __future__ import annotations

import sqlite3
import zlib
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.kinematics import STATE_NAMES

#: the format this module writes (``PRAGMA user_version``)
FORMAT = 3
#: pack the raw samples below a checkpoint once this many sit in small blocks
PACK = 1000
#: the most samples in one packed block
PACK_MAX = 4000
#: zlib level of the packed blocks (I2A, 1000 samples: 1 gives 27.6 bytes a sample, 6 gives
#: 26.5 at 1 µs a sample, 9 gives 26.4 at 2.8 µs)
ZLEVEL = 6

SCHEMA = """
CREATE TABLE wearers (wid INTEGER PRIMARY KEY, home TEXT NOT NULL, wearer TEXT NOT NULL,
                      channels TEXT, packed INTEGER, UNIQUE (home, wearer));
CREATE TABLE raw (wid INTEGER NOT NULL, seq INTEGER NOT NULL, n INTEGER NOT NULL,
                  data BLOB NOT NULL, UNIQUE (wid, seq));
CREATE TABLE answers (wid INTEGER, seq INTEGER, time REAL, x BLOB, sd BLOB, n_missing INTEGER,
                      flags INTEGER, nis REAL, fallback INTEGER NOT NULL DEFAULT 0,
                      PRIMARY KEY (wid, seq)) WITHOUT ROWID;
CREATE TABLE checkpoints (wid INTEGER PRIMARY KEY, seq INTEGER, state BLOB);
"""

#: format 1's tables (migrated on opening; kept for the migration and the benchmark)
SCHEMA_V1 = """
CREATE TABLE IF NOT EXISTS raw (home TEXT, wearer TEXT, seq INTEGER, time REAL, z BLOB,
                                PRIMARY KEY (home, wearer, seq)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS answers (home TEXT, wearer TEXT, seq INTEGER, time REAL, x BLOB,
                                    sd BLOB, n_missing INTEGER, flags INTEGER, nis REAL,
                                    PRIMARY KEY (home, wearer, seq)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS checkpoints (home TEXT, wearer TEXT, seq INTEGER, state BLOB,
                                        PRIMARY KEY (home, wearer)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS meta (home TEXT, wearer TEXT, channels TEXT,
                                 PRIMARY KEY (home, wearer)) WITHOUT ROWID;
"""


# ---- the raw blocks' code (module doc) ------------------------------------------------
def encode_block(t, Z) -> bytes:
    """``data`` of a packed block (first byte 1): time (n,) and channels (n, m) as float64,
    losslessly coded (module doc)."""
    A = np.column_stack([np.asarray(t, np.float64), np.asarray(Z, np.float64).reshape(len(t), -1)])
    u = np.ascontiguousarray(A.T).astype("<f8").view("<u8")   # (k, n): column after column
    d = u.copy()
    d[:, 1:] -= u[:, :-1]                                      # modulo 2^64
    shuffled = d.view(np.uint8).reshape(d.shape[0], d.shape[1], 8).transpose(0, 2, 1)
    return b"\x01" + zlib.compress(np.ascontiguousarray(shuffled).tobytes(), ZLEVEL)


def decode_block(data: bytes, n: int) -> np.ndarray:
    """The (n, 1 + m) float64 array (time, channels) of a block, bit-exact."""
    if data[0] == 0:
        return np.frombuffer(data, "<f8", offset=1).reshape(n, -1).astype(np.float64)
    if data[0] != 1:
        raise InputError(f"a raw block of an unknown code ({data[0]})")
    b = np.frombuffer(zlib.decompress(data[1:]), np.uint8)
    k = b.size // (8 * n)
    d = np.ascontiguousarray(b.reshape(k, 8, n).transpose(0, 2, 1)).view("<u8").reshape(k, n)
    return np.cumsum(d, axis=1, dtype=np.uint64).view("<f8").T.astype(np.float64)


def _runs(seq: np.ndarray, most: int):
    """(start, stop) index pairs of the contiguous runs of sorted ``seq``, each at most
    ``most`` long."""
    bounds = [0, *(np.flatnonzero(np.diff(seq) != 1) + 1).tolist(), len(seq)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        for c in range(a, b, most):
            yield c, min(b, c + most)


class Store:
    """The store folder's database (module doc)."""

    def __init__(self, folder, create: bool = True):
        self.folder = Path(folder)
        if not self.folder.exists():
            if not create:
                raise InputError(f"{folder}: store not found")
            self.folder.mkdir(parents=True)
        self.path = self.folder / "hub.db"
        if not create and not self.path.exists():
            raise InputError(f"{folder}: no hub.db in this folder (not a limbkin store)")
        self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self._wids = {}
        if self._version() != FORMAT:
            self.db.execute("BEGIN IMMEDIATE")       # re-read under the lock: one opener sets up
            try:
                self._setup()
            except BaseException:
                self.db.execute("ROLLBACK")
                self.db.close()
                raise
            self.db.execute("COMMIT")

    def _version(self) -> int:
        return self.db.execute("PRAGMA user_version").fetchone()[0]

    def _setup(self):
        v = self._version()
        if v == FORMAT:
            return
        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if v == 0 and not tables:
            for stmt in SCHEMA.split(";"):
                if stmt.strip():
                    self.db.execute(stmt)
        elif v == 2 and {"raw", "answers"} <= tables and "fallback" not in self._columns("answers"):
            self.db.execute("ALTER TABLE answers ADD COLUMN fallback INTEGER NOT NULL DEFAULT 0")
        elif v == 0 and "raw" in tables and "home" in self._columns("raw"):
            self._migrate_v1()
        else:
            raise InputError(f"{self.path}: not a store this limbkin can read (format {v}, "
                             f"tables {', '.join(sorted(tables)) or 'none'}; this limbkin "
                             f"writes format {FORMAT}): open it with the limbkin that wrote it, "
                             f"or give the service a new store folder")
        self.db.execute(f"PRAGMA user_version = {FORMAT}")

    def _columns(self, table):
        return [r[1] for r in self.db.execute(f"PRAGMA table_info({table})")]

    def _migrate_v1(self):
        """Format 1 -> the current one inside the caller's transaction (module doc)."""
        for stmt in SCHEMA_V1.split(";"):            # (format 1 always had all four)
            if stmt.strip():
                self.db.execute(stmt)
        for t in ("raw", "answers", "checkpoints", "meta"):
            self.db.execute(f"ALTER TABLE {t} RENAME TO {t}_v1")
        for stmt in SCHEMA.split(";"):
            if stmt.strip():
                self.db.execute(stmt)
        self.db.execute("INSERT INTO wearers (home, wearer) SELECT home, wearer FROM "
                        "(SELECT home, wearer FROM meta_v1 UNION SELECT home, wearer FROM answers_v1 "
                        "UNION SELECT home, wearer FROM checkpoints_v1 UNION "
                        "SELECT DISTINCT home, wearer FROM raw_v1) ORDER BY home, wearer")
        self.db.execute("UPDATE wearers SET channels = (SELECT channels FROM meta_v1 m WHERE "
                        "m.home = wearers.home AND m.wearer = wearers.wearer)")
        for wid, home, wearer in self.db.execute("SELECT wid, home, wearer FROM wearers").fetchall():
            cur = self.db.execute("SELECT seq, time, z FROM raw_v1 WHERE home=? AND wearer=? ORDER BY seq",
                                  (home, wearer))
            while rows := cur.fetchmany(PACK_MAX):
                seq = np.array([r[0] for r in rows], np.int64)
                t = np.array([r[1] for r in rows], np.float64)
                Z = np.array([np.frombuffer(r[2], "<f8") for r in rows])
                self._insert_runs(wid, seq, t, Z, PACK_MAX)
            self.db.execute("UPDATE wearers SET packed = coalesce((SELECT max(seq + n) FROM raw "
                            "WHERE wid=?), packed) WHERE wid=?", (wid, wid))
        self.db.execute("INSERT INTO answers (wid, seq, time, x, sd, n_missing, flags, nis) SELECT w.wid, "
                        "a.seq, a.time, a.x, a.sd, a.n_missing, a.flags, a.nis FROM answers_v1 a "
                        "JOIN wearers w USING (home, wearer)")
        self.db.execute("INSERT INTO checkpoints SELECT w.wid, c.seq, c.state FROM checkpoints_v1 c "
                        "JOIN wearers w USING (home, wearer)")
        for t in ("raw", "answers", "checkpoints", "meta"):
            self.db.execute(f"DROP TABLE {t}_v1")

    def close(self):
        self.db.close()

    def _wid(self, home, wearer, create=True):
        """The wearer's integer id (created on first use), or None (``create`` False)."""
        key = (home, wearer)
        if key not in self._wids:
            r = self.db.execute("SELECT wid FROM wearers WHERE home=? AND wearer=?", key).fetchone()
            if r is None:
                if not create:
                    return None
                r = (self.db.execute("INSERT INTO wearers (home, wearer) VALUES (?, ?)", key).lastrowid,)
            self._wids[key] = r[0]
        return self._wids[key]

    # ---- writing (one transaction per message) -------------------------------------
    def begin(self):
        self.db.execute("BEGIN IMMEDIATE")

    def commit(self):
        self.db.execute("COMMIT")

    def set_channels(self, home, wearer, channels):
        self.db.execute("UPDATE wearers SET channels=? WHERE wid=?",
                        (",".join(channels), self._wid(home, wearer)))

    def add_raw(self, home, wearer, rows) -> int:
        """rows: [(seq, time, z (m,))], any order; stores those whose seq is not stored yet
        (a seq is stored once, the first time) and returns how many."""
        if not rows:
            return 0
        wid = self._wid(home, wearer)
        rows = sorted(rows, key=lambda r: int(r[0]))
        lo, hi = int(rows[0][0]), int(rows[-1][0])
        # the blocks that may hold one of lo .. hi: the last one starting before lo, and
        # those starting in lo .. hi (blocks are disjoint runs [seq, seq + n))
        have = self.db.execute(
            "SELECT seq, n FROM raw WHERE wid=?1 AND seq <= ?3 AND seq >= coalesce("
            "(SELECT max(seq) FROM raw WHERE wid=?1 AND seq < ?2), ?2)", (wid, lo, hi)).fetchall()
        runs, last = [], None                            # the new samples' contiguous runs
        for r in rows:
            s = int(r[0])
            if s == last or any(s0 <= s < s0 + n for s0, n in have):
                continue
            if last is not None and s == last + 1 and runs:
                runs[-1].append(r)
            else:
                runs.append([r])
            last = s
        m = len(rows[0][2])
        out = []
        for run in runs:
            A = np.empty((len(run), 1 + m))
            A[:, 0] = [r[1] for r in run]
            A[:, 1:] = [r[2] for r in run]
            out.append((wid, int(run[0][0]), len(run), b"\x00" + A.astype("<f8", copy=False).tobytes()))
        self.db.executemany("INSERT INTO raw VALUES (?, ?, ?, ?)", out)
        return sum(len(run) for run in runs)

    def _insert_runs(self, wid, seq, t, Z, most):
        """Packed blocks of sorted samples: one per contiguous run of at most ``most``."""
        self.db.executemany("INSERT INTO raw VALUES (?, ?, ?, ?)",
                            [(wid, int(seq[a]), b - a, encode_block(t[a:b], Z[a:b]))
                             for a, b in _runs(seq, most)])

    def add_answers(self, home, wearer, rows) -> list[bool]:
        """rows: [(seq, :class:`~limbkin.health.stream.Answer`)]; returns for each whether it
        was new (a seq is stored once)."""
        if not rows:
            return []
        wid = self._wid(home, wearer)
        seqs = [int(s) for s, _ in rows]
        seen = {r[0] for r in self.db.execute("SELECT seq FROM answers WHERE wid=? AND seq BETWEEN ? AND ?",
                                              (wid, min(seqs), max(seqs)))}
        new, out = [], []
        for s, (_, a) in zip(seqs, rows):
            out.append(s not in seen)
            if s in seen:
                continue
            seen.add(s)
            e = a.estimate
            new.append((wid, s, float(e.time), np.asarray(e.mean, "<f8").tobytes(),
                        np.asarray(e.sd, "<f8").tobytes(), int(e.n_missing), int(a.flags),
                        float(a.nis) if np.isfinite(a.nis) else None, int(a.fallback)))
        self.db.executemany("INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", new)
        return out

    def save_checkpoint(self, home, wearer, seq, state: bytes, pack_all: bool = False):
        """Store the wearer's checkpoint taken before ``seq`` (its next seq due) and pack
        the raw samples below it: once ``PACK`` of them sit in small blocks, or whatever
        sits there with ``pack_all`` (the service's clean shutdown) (module doc)."""
        wid = self._wid(home, wearer)
        self.db.execute("INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?)", (wid, int(seq), state))
        self._pack(wid, int(seq), 1 if pack_all else PACK)

    def _pack(self, wid, below, least):
        start = self.db.execute("SELECT packed FROM wearers WHERE wid=?", (wid,)).fetchone()[0]
        start = -(2**62) if start is None else start
        n, end = self.db.execute("SELECT sum(n), max(seq + n) FROM raw WHERE wid=? AND seq>=? "
                                 "AND seq + n <= ?", (wid, start, below)).fetchone()
        if not n or n < least:
            return
        seq, A = self._read(wid, "seq>=? AND seq + n <= ?", (start, below))
        self.db.execute("DELETE FROM raw WHERE wid=? AND seq>=? AND seq + n <= ?", (wid, start, below))
        self._insert_runs(wid, seq, A[:, 0], A[:, 1:], PACK_MAX)
        self.db.execute("UPDATE wearers SET packed=? WHERE wid=?", (int(end), wid))

    # ---- reading ---------------------------------------------------------------------
    def _read(self, wid, where, args):
        """(seq (n,) int64, A (n, 1 + m)) of the blocks matching ``where``, in seq order."""
        rows = self.db.execute(f"SELECT seq, n, data FROM raw WHERE wid=? AND {where} ORDER BY seq",
                               (wid, *args)).fetchall()
        if not rows:
            return np.zeros(0, np.int64), None
        seq = np.concatenate([np.arange(s, s + n, dtype=np.int64) for s, n, _ in rows])
        return seq, np.concatenate([decode_block(d, n) for _, n, d in rows])

    def checkpoint(self, home, wearer):
        """(seq, state bytes) of the wearer's last checkpoint, or None."""
        wid = self._wid(home, wearer, create=False)
        if wid is None:
            return None
        return self.db.execute("SELECT seq, state FROM checkpoints WHERE wid=?", (wid,)).fetchone()

    def raw_since(self, home, wearer, seq):
        """(seq (n,) int64, time (n,), Z (n, m)) of the stored samples with seq >= ``seq``,
        in seq order."""
        wid = self._wid(home, wearer, create=False)
        s, A = np.zeros(0, np.int64), None
        if wid is not None:             # from the block holding ``seq``, if one does
            first = self.db.execute("SELECT seq FROM raw WHERE wid=? AND seq<=? ORDER BY seq DESC LIMIT 1",
                                    (wid, int(seq))).fetchone()
            s, A = self._read(wid, "seq>=?", (int(seq) if first is None else first[0],))
        if A is None:
            return s, np.zeros(0), np.zeros((0, 0))
        keep = s >= seq
        return s[keep], A[keep, 0], A[keep, 1:]

    def wearers(self):
        return self.db.execute("SELECT home, wearer FROM wearers WHERE EXISTS (SELECT 1 FROM answers a "
                               "WHERE a.wid = wearers.wid) ORDER BY home, wearer").fetchall()

    def answer_table(self, home, wearer, t_from=None, t_to=None):
        """The wearer's answers as an estimate table (pandas DataFrame), seq order, with
        ``seq`` first and ``fallback`` last (module doc)."""
        import pandas as pd

        q = "SELECT seq, time, x, sd, n_missing, flags, nis, fallback FROM answers WHERE wid=?"
        args = [self._wid(home, wearer, create=False)]
        if t_from is not None:
            q += " AND time >= ?"
            args.append(float(t_from))
        if t_to is not None:
            q += " AND time <= ?"
            args.append(float(t_to))
        rows = self.db.execute(q + " ORDER BY seq", args).fetchall() if args[0] is not None else []
        if not rows and (home, wearer) not in [tuple(r) for r in self.wearers()]:
            known = ", ".join(f"{h}/{w}" for h, w in self.wearers()) or "none"
            raise InputError(f"{self.folder}: no answers for home '{home}', wearer '{wearer}' "
                             f"(stored: {known})")
        X = np.array([np.frombuffer(r[2], "<f8") for r in rows]).reshape(-1, 6)
        S = np.array([np.frombuffer(r[3], "<f8") for r in rows]).reshape(-1, 6)
        df = pd.DataFrame(X, columns=list(STATE_NAMES))
        df.insert(0, "time", [r[1] for r in rows])
        df.insert(0, "seq", [r[0] for r in rows])
        for i, c in enumerate(STATE_NAMES):
            df[f"{c}_sd"] = S[:, i]
        df["n_missing"] = [r[4] for r in rows]
        df["nis"] = [np.nan if r[6] is None else r[6] for r in rows]
        df["flags"] = [r[5] for r in rows]
        df["fallback"] = [r[7] for r in rows]
        return df

    def fed_table(self, home, wearer):
        """The samples as the wearer's estimator was fed them, a recording table (time,
        channels) in seq order: every answered seq at its answer's time, with the raw
        readings where they came (empty where the service carried a missing seq, or a
        reading whose time did not follow its predecessor's), then the samples received
        but not answered yet.  ``limbkin estimate`` on it gives the service's answers."""
        wid, ch, seq_raw, A = self._raw(home, wearer)
        ans = self.db.execute("SELECT seq, time FROM answers WHERE wid=? ORDER BY seq", (wid,)).fetchall()
        a_seq = np.array([r[0] for r in ans], np.int64)
        a_time = np.array([r[1] for r in ans], float)
        Z = np.full((len(a_seq), len(ch)), np.nan)
        at = np.searchsorted(seq_raw, a_seq)
        hit = (at < len(seq_raw)) & (seq_raw[np.minimum(at, len(seq_raw) - 1)] == a_seq) if len(seq_raw) else \
            np.zeros(len(a_seq), bool)
        src = at[hit]
        same = A[src, 0] == a_time[hit]
        Z[np.flatnonzero(hit)[same]] = A[src[same], 1:]
        last = a_seq[-1] if len(a_seq) else np.iinfo(np.int64).min
        later = seq_raw > last
        return _recording_frame(ch, np.concatenate([a_time, A[later, 0]]), np.vstack([Z, A[later, 1:]]))

    def raw_table(self, home, wearer):
        """The wearer's accepted raw samples as a recording table (time, channels), seq
        order; bit-identical to the samples received."""
        _, ch, _, A = self._raw(home, wearer)
        return _recording_frame(ch, A[:, 0], A[:, 1:])

    def _raw(self, home, wearer):
        """(wid, channels, seq (n,), A (n, 1 + m): time and readings) of every stored raw
        sample of the wearer, decoded once; an InputError naming the store if there are none."""
        wid = self._wid(home, wearer, create=False)
        meta = None if wid is None else self.db.execute("SELECT channels FROM wearers WHERE wid=?",
                                                        (wid,)).fetchone()
        if meta is None or meta[0] is None:
            raise InputError(f"{self.folder}: no raw samples for home '{home}', wearer '{wearer}'")
        ch = meta[0].split(",")
        seq, A = self._read(wid, "1", ())
        return wid, ch, seq, (np.zeros((0, 1 + len(ch))) if A is None else A)


def _recording_frame(channels, time, Z):
    """A recording table (pandas DataFrame): ``time`` then one column per channel."""
    import pandas as pd

    df = pd.DataFrame(Z, columns=list(channels))
    df.insert(0, "time", time)
    return df
