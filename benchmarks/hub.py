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
sample, keyed by names: the format before format 2's packed raw blocks) and of the
current format (:mod:`limbkin.service.store`), one transaction per message as the service
does, and prints for each the bytes per sample of the raw samples and of the answers
(SQLite's ``dbstat``: the pages each table and its indexes occupy), MiB per wearer-day at
50 Hz (4.32 M samples) and the write path's cost: the store calls' time per sample
(begin, raw samples, answers, the checkpoint every 5 s of data, commit, and the clean
shutdown's checkpoint, which packs the last raw samples; the median of 3 alternating
rounds and their range).

``--soak`` runs only the soak run (:func:`soak`): one wearer's ``--soak-seconds`` (default
a day, 4.32 M samples at 50 Hz) with ``--soak-method`` (default ``c-ekf``, the cheapest
online method: the recommended one would take hours of computing per hour of data) through
the broker, the service and the store as fast as the service answers, printing per
``--soak-every`` seconds of data the latency (median, p99, max), the service's and the
broker's RSS, the store's size and the service's CPU over wall time; then the samples sent
against those stored (read from the store: every seq once, the raw samples bit-exact), the
RSS at the start and at the end, the store's size, the wall time, the real-time factor and
each process's CPU over wall time (a reader can tell a shared machine).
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


def rss_mib(pid: int) -> float:
    """Resident memory of a process in MiB (``VmRSS`` of /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def start_hub(tmp: Path, wearers: int, method: str, mode: str = "online"):
    """A broker (persistence on, users ``hub`` and ``dev``) and ``limbkin serve`` with
    ``wearers`` wearers ``h<k>/w`` of ``method`` on it, the service's log in
    ``tmp/service.log`` (a pipe nobody reads would stall a service that logs much).

    Returns (broker, service process); :func:`stop_hub` ends both."""
    broker = Broker(tmp / "broker", users={"hub": "hubpw", "dev": "devpw"})
    broker.folder.mkdir()
    broker.start()
    cfg = tmp / "hub.toml"
    ws = "".join(f'[[wearers]]\nhome = "h{k}"\nwearer = "w"\nlayout = "I2A"\nmode = "{mode}"\n'
                 f'method = "{method}"\n' for k in range(wearers))
    cfg.write_text(f'[broker]\nport = {broker.port}\nusername = "hub"\npassword = "hubpw"\n'
                   f'[store]\npath = "store"\n{ws}')
    svc = subprocess.Popen([sys.executable, "-m", "limbkin", "serve", str(cfg)],
                           stderr=open(tmp / "service.log", "w"), text=True)
    return broker, svc


def stop_hub(svc, broker, client=None):
    """The service's clean stop (SIGTERM: it checkpoints and packs), then the devices'
    client and the broker."""
    svc.terminate()
    svc.wait(120)
    if client is not None:
        client.disconnect()
        client.loop_stop()
    broker.stop()


def devices(port: int, wearers: int, on_estimates, on_status=None, timeout: float = 60.0):
    """The devices' side: one paho client (user ``dev``) subscribed to every wearer's
    estimates and status, returned once each wearer's status has come (the service has
    subscribed, so nothing published from then on is lost).

    ``on_estimates(topic, payload bytes, arrival perf_counter)`` is called for each
    estimate message, ``on_status(topic, status dict)`` for each status, on paho's network
    thread."""
    import paho.mqtt.client as mqtt

    seen = set()

    def on_message(cl, u, m):
        now = time.perf_counter()
        if m.topic.endswith("/status"):
            seen.add(m.topic)
            if on_status is not None:
                on_status(m.topic, json.loads(m.payload))
        else:
            on_estimates(m.topic, m.payload, now)

    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="bench-dev")
    c.username_pw_set("dev", "devpw")
    c.on_message = on_message
    c.connect("127.0.0.1", port)
    c.loop_start()
    c.subscribe([("limbkin/+/w/estimates", 1), ("limbkin/+/w/status", 1)])
    t_wait = time.monotonic()
    while len(seen) < wearers and time.monotonic() - t_wait < timeout:
        time.sleep(0.1)
    return c


def run(wearers: int, seconds: float, method: str, mode: str = "online") -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="limbkin-hub-bench-"))
    broker, svc = start_hub(tmp, wearers, method, mode)
    model = LimbModel.preset("I2A")
    rec = simulate(model, seconds, 50.0, 1, motion="reaching")
    msgs = messages(rec.time, rec.Z, model.channels, 10)
    sent, got, n_ans = {}, {}, [0]
    lock = threading.Lock()

    def on_estimates(topic, payload, now):
        body = json.loads(payload)
        with lock:
            for s in body["seq"]:
                got[(topic.split("/")[1], s)] = now
            n_ans[0] += len(body["seq"])

    c = devices(broker.port, wearers, on_estimates)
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
    stop_hub(svc, broker, c)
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


def _pieces(seconds: float, piece: float, rate: float = 50.0):
    """(first sample, samples) of the simulated pieces a soak run's recording is made of:
    ``piece`` seconds each, the last one the remainder (merged into the one before when it
    is too short to simulate)."""
    from limbkin.simulate import MIN_SAMPLES

    n, per = int(round(seconds * rate)), int(round(piece * rate))
    out = [(a, min(per, n - a)) for a in range(0, n, per)]
    if len(out) > 1 and out[-1][1] < MIN_SAMPLES:
        (a, m), (_, r) = out[-2], out.pop()
        out[-1] = (a, m + r)
    return out


def soak(seconds: float = 86400.0, method: str = "c-ekf", every: float = 3600.0,
         window: int = 40, piece: float = 600.0, batch: int = 10) -> dict:
    """The soak run: one wearer's ``seconds`` of I2A at 50 Hz through the broker, the
    service and its store as fast as the service answers, checked for memory, loss and
    latency over its whole length.

    Why: the short runs of :func:`run` cannot show a leak, a latency that creeps up as the
    store grows, or a sample lost once in a million; a day of one wearer (4.32 M samples)
    can.  The recording is simulated in ``piece``-second pieces (a seed each, time and seq
    running on), the next one while the current one is published, because one
    simulation of a day does not fit memory comfortably and its cost grows faster than its
    length.  "As fast as the service answers": at most ``window`` messages are
    outstanding (published, their estimates not yet back); publishing faster only grows
    the broker's queue, and with it the latency, without bound.  The latency of a message
    is from its publish to the arrival of the estimate of its last sample, summarised
    every ``every`` seconds of data (median, p99, max) so that only one interval's values
    are held.  At the end the store is read back: every seq's answer exactly once, and the
    raw samples exactly the ones sent (a SHA-256 of their float64 bytes on both sides).

    Parameters: ``seconds`` of data; ``method`` of the wearer (mode online); ``every``:
    seconds of data per printed interval; ``window``: messages outstanding; ``piece``:
    seconds simulated at a time; ``batch``: samples per message.

    Returns the figures printed (a dict), the rows per interval under ``intervals``.
    """
    import hashlib
    import resource
    from concurrent.futures import ThreadPoolExecutor

    model = LimbModel.preset("I2A")
    rate = 50.0
    pieces = _pieces(seconds, piece, rate)
    n = sum(m for _, m in pieces)
    n_msgs = sum(-(-m // batch) for _, m in pieces)
    per = max(1, int(round(every * rate / batch)))            # messages per interval
    tmp = Path(tempfile.mkdtemp(prefix="limbkin-hub-soak-"))
    broker, svc = start_hub(tmp, 1, method)
    store_files = lambda: sum(f.stat().st_size for f in (tmp / "store").glob("hub.db*"))  # noqa: E731
    cond = threading.Condition()
    sent_at = {}                      # message index -> publish time (the outstanding ones)
    last_seq = {}                     # message index -> its last seq (the outstanding ones)
    done = {"msgs": 0, "samples": 0, "backlog": 0, "behind": False, "statuses": 0}
    lat = np.empty(per)
    rows = []
    cur = {"k": 0, "n": 0, "t": 0.0, "cpu": 0.0}

    def close_interval(now):
        k, m = cur["k"], cur["n"]
        cpu = cpu_seconds(svc.pid)
        wall = now - cur["t"]
        data_s = (min(per * (k + 1) * batch, n) - per * k * batch) / rate
        r = {"hours": min((k + 1) * per * batch, n) / rate / 3600, "answered": done["samples"],
             "wall": wall, "realtime": data_s / wall if wall > 0 else float("nan"),
             "lat_median": float(np.median(lat[:m])) * 1e3, "lat_p99": float(np.percentile(lat[:m], 99)) * 1e3,
             "lat_max": float(lat[:m].max()) * 1e3, "svc_rss": rss_mib(svc.pid),
             "brk_rss": rss_mib(broker.proc.pid), "store_mib": store_files() / 2**20,
             "svc_cpu_wall": (cpu - cur["cpu"]) / wall if wall > 0 else float("nan"),
             "backlog": done["backlog"]}
        rows.append(r)
        print(f"{r['hours']:>7.2f}{r['answered']:>11}{r['wall']:>8.1f}{r['realtime']:>8.1f}"
              f"{r['lat_median']:>9.0f}{r['lat_p99']:>7.0f}{r['lat_max']:>7.0f}{r['svc_rss']:>9.1f}"
              f"{r['brk_rss']:>9.1f}{r['store_mib']:>10.1f}{r['svc_cpu_wall']:>9.2f}", flush=True)
        cur.update(k=k + 1, n=0, t=now, cpu=cpu)

    def on_estimates(topic, payload, now):
        body = json.loads(payload)
        seqs = body["seq"]
        lo, hi = seqs[0], seqs[-1]
        with cond:
            done["samples"] += len(seqs)
            while done["msgs"] in last_seq and lo <= last_seq[done["msgs"]] <= hi:
                i = done["msgs"]                  # answers come in seq order: messages in turn
                del last_seq[i]
                if i // per != cur["k"]:
                    close_interval(now)
                lat[cur["n"]] = now - sent_at.pop(i)
                cur["n"] += 1
                done["msgs"] += 1
            cond.notify_all()

    def on_status(topic, st):
        done["statuses"] += 1
        done["backlog"] = max(done["backlog"], st.get("backlog") or 0)
        done["behind"] = done["behind"] or bool(st.get("behind"))

    def make(a, m):
        rec = simulate(model, m / rate, rate, 1 + a // max(1, int(round(piece * rate))), motion="reaching")
        t = a / rate + np.arange(m) / rate                 # time running on across pieces
        A = np.column_stack([t, rec.Z])
        return A, messages(t, rec.Z, model.channels, batch, first_seq=a)

    print(f"limbkin hub soak run: {seconds:g} s ({seconds / 3600:.2f} h) of one I2A wearer at 50 Hz, "
          f"{n} samples in {n_msgs} messages of {batch}, method {method} (mode online), at most "
          f"{window} messages outstanding")
    if method == "c-ekf":
        print("(c-ekf: the cheapest online method; the recommended online method, refit-pool, costs "
              "about 0.2 s of computing per second of data (benchmarks/bench.py), so a day through "
              "it would take about 5 hours)")
    c = devices(broker.port, 1, on_estimates, on_status)
    rss0, brk0 = rss_mib(svc.pid), rss_mib(broker.proc.pid)
    print(f"start: service RSS {rss0:.1f} MiB, broker RSS {brk0:.1f} MiB (the service online, no sample yet)")
    print(f"{'hours':>7}{'answered':>11}{'wall s':>8}{'x real':>8}{'lat med':>9}{'p99':>7}{'max':>7}"
          f"{'svc MiB':>9}{'brk MiB':>9}{'store MiB':>10}{'svc CPU':>9}")
    print(f"{'':>7}{'':>11}{'':>8}{'time':>8}{'ms':>9}{'ms':>7}{'ms':>7}{'RSS':>9}{'RSS':>9}{'':>10}"
          f"{'/wall':>9}")
    digest = hashlib.sha256()
    cpu0 = {"svc": cpu_seconds(svc.pid), "brk": cpu_seconds(broker.proc.pid), "me": cpu_seconds(os.getpid())}
    t0 = time.perf_counter()
    cur.update(t=t0, cpu=cpu0["svc"])
    i = 0
    topic_s = "limbkin/h0/w/samples"
    with ThreadPoolExecutor(1) as pool:
        nxt = pool.submit(make, *pieces[0])
        for p in range(len(pieces)):
            A, msgs = nxt.result()
            if p + 1 < len(pieces):
                nxt = pool.submit(make, *pieces[p + 1])          # simulated while this one is sent
            digest.update(np.ascontiguousarray(A, "<f8").tobytes())
            a = pieces[p][0]
            for j, (_, payload) in enumerate(msgs):
                with cond:
                    while i - done["msgs"] >= window:
                        cond.wait()
                    sent_at[i] = time.perf_counter()
                    last_seq[i] = a + min(batch * (j + 1), len(A)) - 1
                c.publish(topic_s, payload, qos=1)
                i += 1
            del A, msgs
    with cond:
        while done["msgs"] < n_msgs and time.perf_counter() - t0 < 6 * 3600:
            cond.wait(1.0)
        close_interval(time.perf_counter())
    wall = time.perf_counter() - t0
    cpu = {"svc": cpu_seconds(svc.pid) - cpu0["svc"], "brk": cpu_seconds(broker.proc.pid) - cpu0["brk"],
           "me": cpu_seconds(os.getpid()) - cpu0["me"]}
    rss1, brk1 = rss_mib(svc.pid), rss_mib(broker.proc.pid)
    load = os.getloadavg()
    stop_hub(svc, broker, c)
    check = check_store(tmp / "store", "h0", "w", n)
    pages = table_bytes(tmp / "store" / "hub.db")
    out = {"samples": n, "messages": n_msgs, "sent_sha": digest.hexdigest(), "wall": wall,
           "realtime": seconds / wall, "rss_start": rss0, "rss_end": rss1, "brk_start": brk0,
           "brk_end": brk1, "cpu": cpu, "load": load, "intervals": rows, "pages": pages,
           "bench_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
           "statuses": done["statuses"], "max_backlog": done["backlog"], "behind": done["behind"],
           **check}
    print(f"end: service RSS {rss1:.1f} MiB (start {rss0:.1f}), broker RSS {brk1:.1f} MiB (start {brk0:.1f}); "
          f"this benchmark's peak RSS {out['bench_rss']:.0f} MiB")
    print(f"samples sent {n}, stored raw {check['raw_samples']} (each seq once: {check['raw_once']}, "
          f"bit-exact: {check['raw_sha'] == out['sent_sha']}), answers stored {check['answers']} "
          f"(seq {check['answer_min']}..{check['answer_max']}, each once: {check['answers_once']})")
    print(f"store at the end: hub.db {pages['file'] / 2**20:.1f} MiB ({pages['file'] / n:.1f} B a sample; "
          f"raw {pages['raw'] / n:.1f} B, answers {pages['answers'] / n:.1f} B, checkpoints "
          f"{pages.get('checkpoints', 0) / 1024:.1f} KiB)")
    print(f"wall {wall:.0f} s for {seconds:g} s of data: {seconds / wall:.1f} x real time; CPU / wall: "
          f"service {cpu['svc'] / wall:.2f}, broker {cpu['brk'] / wall:.2f}, this benchmark "
          f"{cpu['me'] / wall:.2f} ({os.cpu_count()} cores, load average at the end "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}); statuses {done['statuses']}, largest backlog "
          f"the service reported {done['backlog']} messages, behind: {done['behind']}")
    shutil.rmtree(tmp)
    return out


def check_store(folder: Path, home: str, wearer: str, n: int) -> dict:
    """What the store holds of a wearer after a soak run, read from the store itself:
    ``answers`` (rows), ``answers_once`` (the rows are seqs 0 .. n - 1, each exactly
    once), ``answer_min`` / ``answer_max``, ``raw_samples`` (samples in the raw blocks),
    ``raw_once`` (the blocks tile 0 .. n - 1 without overlap) and ``raw_sha`` (the
    SHA-256 of the raw samples' float64 bytes, time then channels, in seq order)."""
    import hashlib
    import sqlite3

    db = sqlite3.connect(f"file:{folder / 'hub.db'}?mode=ro", uri=True)
    wid = db.execute("SELECT wid FROM wearers WHERE home=? AND wearer=?", (home, wearer)).fetchone()[0]
    cnt, dist, lo, hi = db.execute("SELECT count(*), count(DISTINCT seq), min(seq), max(seq) FROM answers "
                                   "WHERE wid=?", (wid,)).fetchone()
    digest, nxt, total, once = hashlib.sha256(), 0, 0, True
    for s, m, data in db.execute("SELECT seq, n, data FROM raw WHERE wid=? ORDER BY seq", (wid,)):
        once &= s == nxt
        nxt, total = s + m, total + m
        digest.update(np.ascontiguousarray(hubstore.decode_block(data, m), "<f8").tobytes())
    db.close()
    return {"answers": cnt, "answers_once": cnt == dist == n and lo == 0 and hi == n - 1,
            "answer_min": lo, "answer_max": hi, "raw_samples": total, "raw_once": once and nxt == n,
            "raw_sha": digest.hexdigest()}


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
    """Format 1 against the current format on the same messages (module doc)."""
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
    current = f"format {hubstore.FORMAT}"
    formats = (("format 1", StoreV1), (current, hubstore.Store))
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
                if name == current:                 # what was written reads back bit-exactly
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
    ap.add_argument("--soak", action="store_true",
                    help="only the soak run: one wearer's --soak-seconds through broker, service and store")
    ap.add_argument("--soak-seconds", type=float, default=86400.0,
                    help="seconds of data of the soak run (default 86400: a day, 4.32 M samples)")
    ap.add_argument("--soak-every", type=float, default=3600.0,
                    help="seconds of data per printed interval of the soak run (default 3600)")
    ap.add_argument("--soak-window", type=int, default=40,
                    help="messages outstanding at most in the soak run (default 40)")
    ap.add_argument("--soak-method", default="c-ekf", help="the soak run's method (default c-ekf)")
    a = ap.parse_args(argv)
    if a.soak:
        soak(a.soak_seconds, a.soak_method, a.soak_every, a.soak_window)
        return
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
