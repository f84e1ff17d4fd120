"""The hub's embedded store: one SQLite database (``hub.db`` in the store folder) in WAL
mode.

Why SQLite: it is in Python's standard library (nothing to install on a hub), a whole
message's work — its raw samples, the answers that became final and, every few seconds,
the wearer's checkpoint — commits in one transaction, so a ``kill -9`` leaves either all
of it or none; WAL lets ``limbkin store export`` read while the service writes; and the
store is one file to back up (``sqlite3 hub.db ".backup copy.db"``).

Tables (each keyed by home, wearer and the device's sample counter ``seq``):

* ``raw``: every sample accepted (time and the channels as float64 bytes, in the layout's
  channel order), so that every answer can be recomputed;
* ``answers``: each sample's answer (the states, their sds, ``n_missing``, ``flags``,
  ``nis``), exactly once per seq;
* ``checkpoints``: the wearer's pipeline state (its stream's snapshot, the reorder buffer,
  the next seq) and the seq it was taken at.
"""
from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.kinematics import STATE_NAMES

SCHEMA = """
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
        self.db.executescript(SCHEMA)

    def close(self):
        self.db.close()

    # ---- writing (one transaction per message) -------------------------------------
    def begin(self):
        self.db.execute("BEGIN IMMEDIATE")

    def commit(self):
        self.db.execute("COMMIT")

    def set_channels(self, home, wearer, channels):
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?, ?)", (home, wearer, ",".join(channels)))

    def add_raw(self, home, wearer, rows):
        """rows: [(seq, time, z (m,))]."""
        self.db.executemany("INSERT OR IGNORE INTO raw VALUES (?, ?, ?, ?, ?)",
                            [(home, wearer, int(s), float(t), np.asarray(z, "<f8").tobytes())
                             for s, t, z in rows])

    def add_answers(self, home, wearer, rows) -> list[bool]:
        """rows: [(seq, Answer)]; returns for each whether it was new (a seq is stored once)."""
        new = []
        for seq, a in rows:
            e = a.estimate
            cur = self.db.execute(
                "INSERT OR IGNORE INTO answers VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (home, wearer, int(seq), float(e.time), np.asarray(e.mean, "<f8").tobytes(),
                 np.asarray(e.sd, "<f8").tobytes(), int(e.n_missing), int(a.flags),
                 float(a.nis) if np.isfinite(a.nis) else None))
            new.append(cur.rowcount == 1)
        return new

    def save_checkpoint(self, home, wearer, seq, state: bytes):
        self.db.execute("INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?, ?)",
                        (home, wearer, int(seq), state))

    # ---- reading ---------------------------------------------------------------------
    def checkpoint(self, home, wearer):
        """(seq, state bytes) of the wearer's last checkpoint, or None."""
        return self.db.execute("SELECT seq, state FROM checkpoints WHERE home=? AND wearer=?",
                               (home, wearer)).fetchone()

    def raw_since(self, home, wearer, seq):
        """[(seq, time, z)] with seq >= ``seq``, in seq order."""
        rows = self.db.execute("SELECT seq, time, z FROM raw WHERE home=? AND wearer=? AND seq>=? "
                               "ORDER BY seq", (home, wearer, int(seq))).fetchall()
        return [(s, t, np.frombuffer(z, "<f8")) for s, t, z in rows]

    def wearers(self):
        return self.db.execute("SELECT DISTINCT home, wearer FROM answers ORDER BY home, wearer").fetchall()

    def answer_table(self, home, wearer, t_from=None, t_to=None):
        """The wearer's answers as an estimate table (pandas DataFrame), seq order."""
        import pandas as pd

        q = "SELECT seq, time, x, sd, n_missing, flags, nis FROM answers WHERE home=? AND wearer=?"
        args = [home, wearer]
        if t_from is not None:
            q += " AND time >= ?"
            args.append(float(t_from))
        if t_to is not None:
            q += " AND time <= ?"
            args.append(float(t_to))
        rows = self.db.execute(q + " ORDER BY seq", args).fetchall()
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
        return df

    def raw_table(self, home, wearer):
        """The wearer's accepted raw samples as a recording table (time, channels)."""
        import pandas as pd

        meta = self.db.execute("SELECT channels FROM meta WHERE home=? AND wearer=?", (home, wearer)).fetchone()
        if meta is None:
            raise InputError(f"{self.folder}: no raw samples for home '{home}', wearer '{wearer}'")
        rows = self.raw_since(home, wearer, -(2**62))
        ch = meta[0].split(",")
        df = pd.DataFrame(np.array([z for _, _, z in rows]).reshape(-1, len(ch)), columns=ch)
        df.insert(0, "time", [t for _, t, _ in rows])
        return df
