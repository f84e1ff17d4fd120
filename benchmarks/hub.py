"""``python benchmarks/hub.py``: the home hub's figures on a real Mosquitto broker.

Starts a broker (persistence on) and ``limbkin serve`` with ``--wearers`` wearers of one
method, then replays a simulated recording of ``--seconds`` for every wearer at once as
fast as the broker takes it (devices publishing batches of 10 samples, QoS 1), and prints:
how many seconds of data per second of wall time the service answered (its real-time
factor: the number of wearers it follows live), the end-to-end latency from a batch's
publish to its estimates' arrival (median, p99, max), the service's and the broker's CPU
time, and the store's size per wearer-day (raw samples + answers, extrapolated from the
run).  Needs ``mosquitto`` on the PATH (or /usr/sbin).
"""
from __future__ import annotations

import argparse
import json
import os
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
from tests.service.broker import Broker  # noqa: E402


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
    return {"wearers": wearers, "method": method, "seconds": seconds, "answered": n_ans[0],
            "total": total, "wall": wall, "realtime": wearers * seconds / wall,
            "lat_median": float(np.median(lat)), "lat_p99": float(np.percentile(lat, 99)),
            "lat_max": float(lat.max()), "cpu_service": cpu_svc, "cpu_broker": cpu_brk,
            "store_mb_per_day": db / 2**20 / (wearers * seconds) * 86400}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wearers", default="1,4", help="comma-separated wearer counts")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--methods", default="c-ekf,refit-pool")
    a = ap.parse_args(argv)
    print(f"limbkin hub benchmark: {a.seconds:g} s of I2A per wearer, replayed at max speed")
    print(f"{'method':<12}{'wearers':>8}{'answered':>10}{'x real time':>12}{'lat med ms':>11}"
          f"{'p99':>9}{'max':>9}{'svc CPU s':>10}{'brk CPU s':>10}{'MiB/day':>9}")
    for method in a.methods.split(","):
        for w in (int(x) for x in a.wearers.split(",")):
            r = run(w, a.seconds, method)
            print(f"{method:<12}{w:>8}{r['answered']:>10}{r['realtime']:>12.1f}{r['lat_median']:>11.0f}"
                  f"{r['lat_p99']:>9.0f}{r['lat_max']:>9.0f}{r['cpu_service']:>10.1f}"
                  f"{r['cpu_broker']:>10.2f}{r['store_mb_per_day']:>9.0f}", flush=True)


if __name__ == "__main__":
    main()
