"""``python benchmarks/hub.py``: the home hub's figures on a real Mosquitto broker.

Starts a broker (persistence on) and ``limbkin serve`` with ``--wearers`` wearers of one
method, then replays a simulated recording of ``--seconds`` for every wearer at once as
fast as the broker takes it (devices publishing batches of 10 samples, QoS 1), and prints:
how many seconds of data per second of wall time the service answered (its real-time
factor: the number of wearers it follows live), the end-to-end latency from a batch's
publish to its estimates' arrival (median, p99, max), the service's and the broker's CPU
time, the store's size per wearer-day (the whole file, extrapolated from the run: its
constant part, a checkpoint and free pages, is scaled up with it) and the raw samples'
and the answers' bytes per sample (the pages of each table, after the service's clean
stop).  Needs ``mosquitto`` on the PATH (or /usr/sbin).

Then (no broker: the same work the service does per message, computed first) it writes
``--store-seconds`` of one wearer's messages into a store of format 1 (one row per raw
sample, keyed by names: the format before) and of format 2 (the current one,
:mod:`limbkin.service.store`), one transaction per message as the service does, and prints
for each the bytes per sample of the raw samples and of the answers (SQLite's ``dbstat``:
the pages each table and its indexes occupy), MiB per wearer-day at 50 Hz (4.32 M
samples) and the write path's cost: the store calls' time per sample (begin, raw samples,
answers, the checkpoint every 5 s of data, commit, and the clean shutdown's checkpoint,
which packs the last raw samples; the median of 3 alternating rounds and their range).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from limbkin.model import LimbModel  # noqa: E402
from limbkin.service.replay import messages  # noqa: E402
from limbkin.simulate import simulate  # noqa: E402
from limbkin.service import store as hubstore  # noqa: E402
from limbkin.service.config import WearerConfig  # noqa: E402
from limbkin.service.wearer import WearerPipeline, parse_samples  # noqa: E402
from tests.service.broker import Broker  # noqa: E402

DAY = 86400 * 50              # samples a wearer-day at 50 Hz


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (from /proc)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def run(wearers: int, seconds: float, method: str, mode: str = "online") -> dict:
    import paho.mqtt.client as mqtt

    tmp = Path(tempfile.mkdtemp(prefix="limbkin-hub-bench-"))
    broker = Broker(tmp / "broker", users={"hub": "hubpw", "dev": "devpw"})
    broker.folder.mkdir()
    broker.start()
    cfg = tmp / "hub.toml"
    ws = "".join(f'[[wearers]]\nhome = "h{k}"\nwearer = "w"\nlayout = "I2A"\nmode = "{mode}"\n'
                 f'method = "{method}"\n' for k in range(wearers))
    cfg.write_text(f'[broker]\nport = {broker.port}\nusername = "hub"\npassword = "hubpw"\n'
                   f'[store]\npath = "store"\n{ws}')
    svc = subprocess.Popen([sys.executable, "-m", "limbkin", "serve", str(cfg)],
                           stderr=subprocess.PIPE, text=True)
    model = LimbModel.preset("I2A")
    rec = simulate(model, seconds, 50.0, 1, motion="reaching")
    msgs = messages(rec.time, rec.Z, model.channels, 10)
    sent, got, n_ans = {}, {}, [0]
    lock = threading.Lock()

    def on_message(cl, u, m):
        if m.topic.endswith("/status"):
            st = json.loads(m.payload)
            with lock:
                got.setdefault(("status", m.topic), st)
            return
        body = json.loads(m.payload)
        now = time.perf_counter()
        with lock:
            for s in body["seq"]:
                got[(m.topic.split("/")[1], s)] = now
            n_ans[0] += len(body["seq"])

    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-dev")
    c.username_pw_set("dev", "devpw")
    c.on_message = on_message
    c.connect("127.0.0.1", broker.port)
    c.loop_start()
    c.subscribe([("limbkin/+/w/estimates", 1), ("limbkin/+/w/status", 1)])
    t_wait = time.monotonic()
    while sum(1 for k in got if k[0] == "status") < wearers and time.monotonic() - t_wait < 60:
        time.sleep(0.1)
    cpu0_svc, cpu0_brk = cpu_seconds(svc.pid), cpu_seconds(broker.proc.pid)
    t0 = time.perf_counter()
    for i, (_, payload) in enumerate(msgs):          # all wearers at once, batch by batch
        for k in range(wearers):
            now = time.perf_counter()
            for s in range(10 * i, min(10 * i + 10, len(rec.time))):
                sent[(f"h{k}", s)] = now
            c.publish(f"limbkin/h{k}/w/samples", payload, qos=1)
    total = wearers * len(rec.time)
    while n_ans[0] < total and time.perf_counter() - t0 < 3600:
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    cpu_svc, cpu_brk = cpu_seconds(svc.pid) - cpu0_svc, cpu_seconds(broker.proc.pid) - cpu0_brk
    svc.terminate()
    svc.wait(60)
    c.disconnect()
    c.loop_stop()
    broker.stop()
    lat = np.array([got[k] - sent[k] for k in sent if k in got]) * 1e3
    db = sum(f.stat().st_size for f in (tmp / "store").glob("hub.db*"))
    pages = table_bytes(tmp / "store" / "hub.db")
    return {"raw_b": pages["raw"] / total, "ans_b": pages["answers"] / total,
            "wearers": wearers, "method": method, "seconds": seconds, "answered": n_ans[0],
            "total": total, "wall": wall, "realtime": wearers * seconds / wall,
            "lat_median": float(np.median(lat)), "lat_p99": float(np.percentile(lat, 99)),
            "lat_max": float(lat.max()), "cpu_service": cpu_svc, "cpu_broker": cpu_brk,
            "store_mb_per_day": db / 2**20 / (wearers * seconds) * 86400}


def table_bytes(path) -> dict:
    """Bytes of the pages each table of an SQLite file occupies, its indexes included
    (``dbstat``), and ``file``: the file's size."""
    import sqlite3

    db = sqlite3.connect(path)
    idx = dict(db.execute("SELECT name, tbl_name FROM sqlite_master WHERE type='index'").fetchall())
    out = {"file": Path(path).stat().st_size}
    for name, size in db.execute("SELECT name, sum(pgsize) FROM dbstat GROUP BY name"):
        t = idx.get(name, name)
        out[t] = out.get(t, 0) + size
    db.close()
    return out


class StoreV1:
    """The writer of store format 1 (limbkin before format 2), as it was: one row per raw
    sample and per answer, keyed by the home and wearer names."""

    def __init__(self, folder):
        import sqlite3

        Path(folder).mkdir(parents=True)
        self.db = sqlite3.connect(Path(folder) / "hub.db", isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(hubstore.SCHEMA_V1)

    def begin(self):
        self.db.execute("BEGIN IMMEDIATE")

    def commit(self):
        self.db.execute("COMMIT")

    def close(self):
        self.db.close()

    def set_channels(self, home, wearer, channels):
        self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?, ?)", (home, wearer, ",".join(channels)))

    def add_raw(self, home, wearer, rows):
        self.db.executemany("INSERT OR IGNORE INTO raw VALUES (?, ?, ?, ?, ?)",
                            [(home, wearer, int(s), float(t), np.asarray(z, "<f8").tobytes())
                             for s, t, z in rows])

    def add_answers(self, home, wearer, rows):
        for seq, a in rows:
            e = a.estimate
            self.db.execute("INSERT OR IGNORE INTO answers VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                            (home, wearer, int(seq), float(e.time), np.asarray(e.mean, "<f8").tobytes(),
                             np.asarray(e.sd, "<f8").tobytes(), int(e.n_missing), int(a.flags),
                             float(a.nis) if np.isfinite(a.nis) else None))

    def save_checkpoint(self, home, wearer, seq, state, pack_all=False):
        self.db.execute("INSERT OR REPLACE INTO checkpoints VALUES (?, ?, ?, ?)",
                        (home, wearer, int(seq), state))


def store_figures(seconds: float, method: str = "c-ekf", checkpoint_s: float = 5.0,
                  rounds: int = 3) -> list[dict]:
    """Format 1 against format 2 on the same messages (module doc)."""
    model = LimbModel.preset("I2A")
    rec = simulate(model, seconds, 50.0, 2, motion="reaching")
    rec.Z[np.random.default_rng(0).random(rec.Z.shape) < 0.01] = np.nan     # some missing readings
    pipe = WearerPipeline(WearerConfig("home1", "w1", "I2A", "online", method=method))
    work, last = [], None
    for _, payload in messages(rec.time, rec.Z, model.channels, 10):
        rows = pipe.accept(*parse_samples(payload.encode(), pipe.channels))
        answers = pipe.release()
        cp = None
        if last is None or pipe.last_time - last >= checkpoint_s:
            cp, last = (pipe.next_seq, pipe.snapshot()), pipe.last_time
        work.append((rows, answers, cp))
    final = (pipe.next_seq, pipe.snapshot())
    n = len(rec.time)
    formats = (("format 1", StoreV1), ("format 2", hubstore.Store))
    out = {name: {"format": name, "samples": n, "us": []} for name, _ in formats}
    for rnd in range(rounds):                      # alternating: a shared machine drifts
        for name, make in formats:
            folder = Path(tempfile.mkdtemp(prefix="limbkin-store-bench-")) / "store"
            s = make(folder)
            s.set_channels("home1", "w1", model.channels)
            t0 = time.perf_counter()
            for rows, answers, cp in work:
                s.begin()
                s.add_raw("home1", "w1", rows)
                s.add_answers("home1", "w1", answers)
                if cp is not None:
                    s.save_checkpoint("home1", "w1", *cp)
                s.commit()
            s.begin()                               # the clean shutdown's checkpoint
            s.save_checkpoint("home1", "w1", *final, pack_all=True)
            s.commit()
            out[name]["us"].append((time.perf_counter() - t0) / n * 1e6)
            s.close()
            if rnd == 0:
                b = table_bytes(folder / "hub.db")
                out[name].update(raw_b=b["raw"] / n, ans_b=b["answers"] / n, cp_kib=b["checkpoints"] / 1024,
                                 file_b=b["file"] / n)
                if name == "format 2":              # what was written reads back bit-exactly
                    back = hubstore.Store(folder, create=False).raw_table("home1", "w1")
                    A = np.column_stack([rec.time, rec.Z])
                    assert np.array_equal(back.to_numpy().view("<u8"), A.view("<u8")), "raw not bit-exact"
            shutil.rmtree(folder.parent)
    for r in out.values():
        r["us_range"] = (min(r["us"]), max(r["us"]))
        r["us"] = float(np.median(r["us"]))
    return list(out.values())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wearers", default="1,4", help="comma-separated wearer counts")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--methods", default="c-ekf,refit-pool")
    ap.add_argument("--store-seconds", type=float, default=180.0,
                    help="seconds of data for the store's figures (0: skip them)")
    ap.add_argument("--store-only", action="store_true", help="only the store's figures (no broker)")
    a = ap.parse_args(argv)
    if not a.store_only:
        live(a)
    if a.store_seconds > 0:
        print(f"\nthe store, {a.store_seconds:g} s of I2A (4 channels, 50 Hz, 1 % readings missing) "
              f"written message by message (10 samples), per sample and per wearer-day "
              f"({DAY / 1e6:.2f} M samples):")
        print(f"{'':<10}{'raw B':>8}{'answers B':>11}{'raw MiB/day':>13}{'answers MiB/day':>17}"
              f"{'file B':>8}{'checkpoint KiB':>16}{'write us':>10}{'(range)':>14}")
        for r in store_figures(a.store_seconds):
            print(f"{r['format']:<10}{r['raw_b']:>8.1f}{r['ans_b']:>11.1f}{r['raw_b'] * DAY / 2**20:>13.0f}"
                  f"{r['ans_b'] * DAY / 2**20:>17.0f}{r['file_b']:>8.1f}{r['cp_kib']:>16.1f}"
                  f"{r['us']:>10.1f}{r['us_range'][0]:>7.1f}-{r['us_range'][1]:<6.1f}", flush=True)
        print("(raw uncompressed: 40 B a sample, time and 4 channels as float64; file B: the "
              "whole file over the samples, checkpoint and free pages included)")


def live(a):
    print(f"limbkin hub benchmark: {a.seconds:g} s of I2A per wearer, replayed at max speed")
    print(f"{'method':<12}{'wearers':>8}{'answered':>10}{'x real time':>12}{'lat med ms':>11}"
          f"{'p99':>9}{'max':>9}{'svc CPU s':>10}{'brk CPU s':>10}{'MiB/day':>9}{'raw B':>7}{'ans B':>7}")
    for method in a.methods.split(","):
        for w in (int(x) for x in a.wearers.split(",")):
            r = run(w, a.seconds, method)
            print(f"{method:<12}{w:>8}{r['answered']:>10}{r['realtime']:>12.1f}{r['lat_median']:>11.0f}"
                  f"{r['lat_p99']:>9.0f}{r['lat_max']:>9.0f}{r['cpu_service']:>10.1f}"
                  f"{r['cpu_broker']:>10.2f}{r['store_mb_per_day']:>9.0f}{r['raw_b']:>7.1f}"
                  f"{r['ans_b']:>7.1f}", flush=True)


if __name__ == "__main__":
    main()
