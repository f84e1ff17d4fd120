"""limbkin serve on the real Mosquitto broker: a replayed recording's answers equal
limbkin.estimate's; duplicates, reordering, missing and malformed messages; kill -9 and a
broker restart lose nothing."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import limbkin
from limbkin.model import LimbModel
from limbkin.service.replay import messages
from limbkin.service.store import Store
from limbkin.simulate import simulate

from .broker import Broker, have_mosquitto

pytestmark = pytest.mark.skipif(not have_mosquitto(), reason="mosquitto not installed "
                                "(.ci/run installs it; CI fails without it)")
I2A = LimbModel.preset("I2A")
USERS = {"limbkin-hub": "hubpw", "home1": "h1pw"}


@pytest.fixture
def broker(tmp_path):
    b = Broker(tmp_path / "broker", users=USERS)
    b.folder.mkdir()
    b.start()
    yield b
    b.stop()


def hub_toml(tmp_path, port, mode="online", method="c-ekf", checkpoint_s=1.0, window=20):
    p = tmp_path / "hub.toml"
    meth = f'method = "{method}"\n' if method else ""
    p.write_text(f"""[broker]
host = "127.0.0.1"
port = {port}
username = "limbkin-hub"
password = "hubpw"
client_id = "hub-test"
[store]
path = "store"
checkpoint_s = {checkpoint_s}
[[wearers]]
home = "home1"
wearer = "w1"
layout = "I2A"
mode = "{mode}"
reorder_window = {window}
{meth}""")
    return p


def start_service(cfg):
    return subprocess.Popen([sys.executable, "-m", "limbkin", "serve", str(cfg)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Device:
    """A paho client publishing sample messages as home1's device."""

    def __init__(self, port, ca=None):
        import paho.mqtt.client as mqtt

        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="dev-home1-w1")
        self.c.username_pw_set("home1", "h1pw")
        if ca is not None:
            self.c.tls_set(ca_certs=str(ca))
        self.c.connect("127.0.0.1", port)
        self.c.loop_start()
        self.status = {}
        self.c.on_message = lambda cl, u, m: self.status.update(json.loads(m.payload))
        self.c.subscribe("limbkin/home1/w1/status", qos=1)

    def wait_online(self):
        """Until the service has subscribed (its session exists from then on)."""
        wait_for(lambda: self.status.get("state") == "online", 30, "the service online")
        return self

    def send(self, payload):
        self.c.publish("limbkin/home1/w1/samples", payload, qos=1).wait_for_publish(10)

    def close(self):
        self.c.disconnect()
        self.c.loop_stop()


def wait_for(cond, timeout=60.0, what=""):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def stored(tmp_path):
    """The store's answers for home1/w1 (None while there are none yet)."""
    from limbkin.errors import InputError

    try:
        s = Store(tmp_path / "store", create=False)
    except InputError:
        return None
    try:
        return s.answer_table("home1", "w1")
    except InputError:
        return None
    finally:
        s.close()


def n_stored(tmp_path):
    d = stored(tmp_path)
    return 0 if d is None else len(d)


def stop(proc):
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    return proc.returncode, err


def _recording(seconds=8.0, seed=3):
    r = simulate(I2A, seconds, 50.0, seed, motion="reaching")
    return r


def test_a_replayed_recording_is_answered_as_limbkin_estimate(tmp_path, broker):
    r = _recording()
    svc = start_service(hub_toml(tmp_path, broker.port))
    try:
        dev = Device(broker.port).wait_online()
        for _, payload in messages(r.time, r.Z, I2A.channels, 10):
            dev.send(payload)
        wait_for(lambda: n_stored(tmp_path) == len(r.time), what="every answer stored")
        wait_for(lambda: dev.status.get("last_seq_answered") == len(r.time) - 1, what="status")
        assert dev.status["state"] == "online" and dev.status["method"] == "c-ekf"
        dev.close()
    finally:
        rc, err = stop(svc)
    assert rc == 0, err
    d = stored(tmp_path)
    want = limbkin.estimate(limbkin.Recording(r.time, r.Z, I2A), "online", method="c-ekf")
    assert d["seq"].tolist() == list(range(len(r.time)))
    np.testing.assert_array_equal(d[["phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]].to_numpy(),
                                  want.mean)
    np.testing.assert_array_equal(d["flags"].to_numpy(), want.health.flags)
    # read back from the command line: Parquet answers, and the raw samples as a recording
    import pandas as pd

    from limbkin.cli.main import main

    store = str(tmp_path / "store")
    assert main(["store", "export", store, "--home", "home1", "--wearer", "w1", "-o",
                 str(tmp_path / "est.parquet")]) == 0
    np.testing.assert_array_equal(pd.read_parquet(tmp_path / "est.parquet")["phi2"], want.mean[:, 3])
    assert main(["store", "export", store, "--home", "home1", "--wearer", "w1", "--raw", "-o",
                 str(tmp_path / "raw.csv")]) == 0
    again = limbkin.estimate(limbkin.read_recording(tmp_path / "raw.csv", "I2A"), "online", method="c-ekf")
    np.testing.assert_array_equal(again.mean, want.mean)
    assert main(["store", "export", store, "--home", "home9", "--wearer", "w1", "-o",
                 str(tmp_path / "x.csv")]) == 2


def test_duplicates_reordering_gaps_and_malformed_messages(tmp_path, broker):
    r = _recording(4.0)
    msgs = [p for _, p in messages(r.time, r.Z, I2A.channels, 10)]
    svc = start_service(hub_toml(tmp_path, broker.port, window=20))
    try:
        dev = Device(broker.port).wait_online()
        order = [0, 2, 1, 1, 3, 5, 4] + list(range(6, len(msgs)))   # swapped pairs, a duplicate
        del order[order.index(8)]                                   # message 8 (seq 80-89) never comes
        for i in order:
            dev.send(msgs[i])
        dev.send(b"{not json")
        dev.send(json.dumps({"seq": [1000], "time": [99.0]}))       # channels missing
        wait_for(lambda: n_stored(tmp_path) == len(r.time), what="every seq answered")
        wait_for(lambda: len(dev.status.get("errors", [])) >= 2, what="errors on the status topic")
        st = dev.status
        dev.close()
    finally:
        rc, err = stop(svc)
    assert rc == 0, err
    d = stored(tmp_path)
    assert d["seq"].tolist() == list(range(len(r.time)))            # once each, in order
    assert (d.loc[80:89, "n_missing"] == 4).all() and (d.loc[80:89, "flags"] & 1).all()
    assert (d.drop(index=range(80, 90))["n_missing"] == 0).all()
    assert st["duplicates"] == 10
    assert any("not valid JSON" in e for e in st["errors"])
    assert any("key 'acc21_x' missing" in e for e in st["errors"])
    # the samples that did come are answered as the recording with those 10 missing
    Z = r.Z.copy()
    Z[80:90] = np.nan
    t = r.time.copy()
    want = limbkin.estimate(limbkin.Recording(t, Z, I2A), "online", method="c-ekf")
    np.testing.assert_allclose(d["phi1"].to_numpy(), want.mean[:, 0], atol=1e-12)
    # the raw export is what the estimator was fed (the gap's rows empty, at the carried
    # times): estimating it again gives the stored answers exactly
    from limbkin.cli.main import main

    assert main(["store", "export", str(tmp_path / "store"), "--home", "home1", "--wearer", "w1",
                 "--raw", "-o", str(tmp_path / "raw.csv")]) == 0
    rec = limbkin.read_recording(tmp_path / "raw.csv", "I2A")
    assert len(rec.time) == len(r.time) and np.isnan(rec.Z[80:90]).all()
    again = limbkin.estimate(rec, "online", method="c-ekf")
    np.testing.assert_array_equal(again.mean, d[["phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]].to_numpy())


def test_kill_9_and_a_broker_restart_lose_nothing(tmp_path, broker):
    r = _recording(12.0, seed=4)
    msgs = [p for _, p in messages(r.time, r.Z, I2A.channels, 10)]
    cfg = hub_toml(tmp_path, broker.port, checkpoint_s=1.0)
    svc = start_service(cfg)
    dev = Device(broker.port).wait_online()
    for p in msgs[:20]:
        dev.send(p)
    wait_for(lambda: n_stored(tmp_path) >= 150, what="some answers")
    svc.send_signal(signal.SIGKILL)                # no checkpoint, no goodbye
    svc.wait(10)
    for p in msgs[20:40]:                          # the broker queues these for the hub's session
        dev.send(p)
    svc = start_service(cfg)
    wait_for(lambda: n_stored(tmp_path) >= 400, what="the restarted service catching up")
    dev.close()
    broker.stop()                                  # the broker goes away mid-stream ...
    time.sleep(1.0)
    broker.start()                                 # ... and comes back on the same port
    dev = Device(broker.port)
    for p in msgs[40:]:
        dev.send(p)
    wait_for(lambda: n_stored(tmp_path) == len(r.time), timeout=90, what="every seq stored")
    dev.close()
    rc, err = stop(svc)
    assert rc == 0, err
    d = stored(tmp_path)
    assert d["seq"].tolist() == list(range(len(r.time)))
    want = limbkin.estimate(limbkin.Recording(r.time, r.Z, I2A), "online", method="c-ekf")
    np.testing.assert_array_equal(d["phi1"].to_numpy(), want.mean[:, 0])
    raw = Store(tmp_path / "store", create=False).raw_table("home1", "w1")
    assert len(raw) == len(r.time)                 # each sample once, bit for bit
    np.testing.assert_array_equal(raw.to_numpy().view("<u8"), np.column_stack([r.time, r.Z]).view("<u8"))


def test_bad_configurations_stop_before_anything_starts(tmp_path):
    from limbkin.cli.main import main

    p = tmp_path / "hub.toml"
    cases = {
        '[broker]\nhost = "x"\n[store]\npath = "s"\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="I2A"\nmode="online"\n':
            "keys 'username' and 'password'",
        '[broker]\nallow_anonymous = true\nprot = 1\n[store]\npath = "s"\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="I2A"\nmode="online"\n':
            "unknown key 'prot'",
        '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="XYZ"\nmode="online"\n':
            "XYZ",
        '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="I2A"\nmode="offline"\n':
            "key 'mode'",
        '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[[wearers]]\nhome="h/1"\nwearer="w"\nlayout="I2A"\nmode="online"\n':
            "key 'home'",
        '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[service]\nbehind_messages = 0\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="I2A"\nmode="online"\n':
            "key 'behind_messages'",
        '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[service]\nbehind = 5\n[[wearers]]\nhome="h"\nwearer="w"\nlayout="I2A"\nmode="online"\n':
            "[service]: unknown key 'behind'",
    }
    for text, expected in cases.items():
        p.write_text(text)
        proc = subprocess.run([sys.executable, "-m", "limbkin", "serve", str(p)], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode == 2, (text, proc.stderr)
        assert proc.stderr.startswith("limbkin: error: ") and expected in proc.stderr, proc.stderr
        assert proc.stderr.count("\n") == 1 and not (tmp_path / "s").exists()


def test_the_service_and_replay_over_tls(tmp_path):
    """hub.toml tls = true with the CA of deploy/make-tls.sh; limbkin replay over mqtts://."""
    from pathlib import Path

    tls = tmp_path / "tls"
    subprocess.run(["bash", str(Path(__file__).resolve().parents[2] / "deploy" / "make-tls.sh"),
                    str(tls), "127.0.0.1"], check=True, capture_output=True)
    b = Broker(tmp_path / "broker", users=USERS,
               tls={"cafile": str(tls / "ca.crt"), "certfile": str(tls / "server.crt"),
                    "keyfile": str(tls / "server.key")})
    b.folder.mkdir()
    b.start()
    cfg = hub_toml(tmp_path, b.port)
    cfg.write_text(cfg.read_text().replace('client_id = "hub-test"\n',
                                           f'client_id = "hub-test"\ntls = true\nca_file = "{tls / "ca.crt"}"\n'))
    r = _recording(3.0)
    rec = tmp_path / "rec.csv"
    from limbkin.io import write_recording

    write_recording(rec, r.time, r.Z, I2A.channels)
    svc = start_service(cfg)
    try:
        watch = Device(b.port, ca=tls / "ca.crt").wait_online()   # the service has subscribed
        p = subprocess.run([sys.executable, "-m", "limbkin", "replay", str(rec), "--home", "home1",
                            "--wearer", "w1", "--broker", f"mqtts://home1:h1pw@127.0.0.1:{b.port}",
                            "--ca-file", str(tls / "ca.crt"), "--speed", "max"],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr
        wait_for(lambda: n_stored(tmp_path) == len(r.time), what="answers over TLS")
        bad = subprocess.run([sys.executable, "-m", "limbkin", "replay", str(rec), "--home", "home1",
                              "--wearer", "w1", "--broker", f"mqtt://home1:h1pw@127.0.0.1:{b.port}"],
                             capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and bad.stderr.startswith("limbkin: error: --broker")
        watch.close()
    finally:
        rc, err = stop(svc)
        b.stop()
    assert rc == 0, err


def test_a_service_that_falls_behind_says_so_and_loses_nothing(tmp_path, broker):
    """With a dear method and ``behind_messages = 3``, a burst of 60 messages queues up: the
    status says ``behind`` while it drains and ``behind`` false once caught up, and every
    sample is answered once, in order."""
    import paho.mqtt.client as mqtt

    r = _recording(12.0)
    msgs = [p for _, p in messages(r.time, r.Z, I2A.channels, 10)]
    cfg = hub_toml(tmp_path, broker.port, method="refit-filter")
    cfg.write_text(cfg.read_text().replace("[[wearers]]", "[service]\nbehind_messages = 3\n[[wearers]]"))
    seen = []
    watch = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="watcher")
    watch.username_pw_set("home1", "h1pw")
    watch.on_message = lambda cl, u, m: seen.append(json.loads(m.payload))
    watch.connect("127.0.0.1", broker.port)
    watch.subscribe("limbkin/home1/w1/status", qos=1)
    watch.loop_start()
    svc = start_service(cfg)
    try:
        dev = Device(broker.port).wait_online()
        for m in msgs:
            dev.send(m)
        wait_for(lambda: n_stored(tmp_path) == len(r.time), 240, "every seq answered")
        wait_for(lambda: seen and seen[-1].get("behind") is False and seen[-1].get("backlog") == 0,
                 30, "a caught-up status")
        dev.close()
    finally:
        rc, err = stop(svc)
        watch.loop_stop()
        watch.disconnect()
    assert rc == 0, err
    assert any(s.get("behind") for s in seen), "the status never said behind"
    assert max(s.get("backlog", 0) for s in seen) > 3
    assert "falling behind" in err and "caught up" in err
    assert stored(tmp_path)["seq"].tolist() == list(range(len(r.time)))
