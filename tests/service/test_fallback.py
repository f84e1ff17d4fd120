"""A wearer that falls behind is switched to its ``fallback_method``: on the real Mosquitto
broker a burst with a dear method and a bound of 3 messages switches it, flags every
answer the fallback gives (store and estimate messages), says so on the status topic,
switches back once caught up, and a kill -9 after the switch still stores every seq once;
the pipeline's switch carries a lagged method's owed answers and the last answer's state,
and restores from a checkpoint; a bad option is one error naming its key; a format-2 store
gains the ``fallback`` column."""
import json
import signal

import numpy as np
import pytest

from limbkin.model import LimbModel
from limbkin.service.config import WearerConfig
from limbkin.service.replay import messages
from limbkin.service.store import Store
from limbkin.service.wearer import WearerPipeline
from limbkin.simulate import simulate

from .broker import have_mosquitto
from .test_service import Device, broker, hub_toml, n_stored, start_service, stop, stored, wait_for  # noqa: F401

I2A = LimbModel.preset("I2A")
STATES = ["phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]
needs_broker = pytest.mark.skipif(not have_mosquitto(), reason="mosquitto not installed "
                                  "(.ci/run installs it; CI fails without it)")


def fallback_toml(tmp_path, port, bound=3):
    """hub.toml of one wearer on ``refit-pool`` (dear) with ``c-ekf`` as its fallback."""
    cfg = hub_toml(tmp_path, port, method="refit-pool", checkpoint_s=1.0)
    cfg.write_text(cfg.read_text() + f'fallback_method = "c-ekf"\nfallback_messages = {bound}\n')
    return cfg


class Watcher(Device):
    """A device that also keeps every status and every estimate message it gets."""

    def __init__(self, port):
        super().__init__(port)
        self.seen, self.estimates = [], []

        def on_message(cl, u, m):
            body = json.loads(m.payload)
            if m.topic.endswith("/status"):
                self.status.update(body)
                self.seen.append(body)
            else:
                self.estimates.append(body)

        self.c.on_message = on_message
        self.c.subscribe("limbkin/home1/w1/estimates", qos=1)


def published_fallback(w):
    """{seq: fallback} of the estimate messages received."""
    return {s: f for e in w.estimates for s, f in zip(e["seq"], e["fallback"])}


@needs_broker
def test_a_wearer_behind_is_switched_flagged_and_switched_back(tmp_path, broker):  # noqa: F811
    r = simulate(I2A, 12.0, 50.0, 3, motion="reaching")
    msgs = [p for _, p in messages(r.time, r.Z, I2A.channels, 10)]
    svc = start_service(fallback_toml(tmp_path, broker.port))
    try:
        dev = Watcher(broker.port).wait_online()
        for p in msgs:                              # a burst: the dear method cannot keep up
            dev.send(p)
        wait_for(lambda: n_stored(tmp_path) == len(r.time), 120, "every seq answered")
        wait_for(lambda: dev.status.get("backlog") == 0 and dev.status.get("fallback") is False
                 and len(published_fallback(dev)) == len(r.time), 30, "a caught-up status")
        dev.close()
    finally:
        rc, err = stop(svc)
    assert rc == 0, err
    d = stored(tmp_path)
    assert d["seq"].tolist() == list(range(len(r.time)))          # each seq once, in order
    fb = d["fallback"].to_numpy()
    assert 0 < fb.sum() < len(fb), fb.sum()                        # switched, and not from the start
    assert published_fallback(dev) == dict(zip(d["seq"], fb))     # the estimates carry the flag
    on = [s for s in dev.seen if s.get("fallback")]
    assert on and all(s["method"] == "c-ekf" and s["fallback_method"] == "c-ekf" for s in on)
    first = min(s["fallback_since"] for s in on)
    assert fb[first] == 1 and (first == 0 or fb[first - 1] == 0)   # flagged from the switch on
    assert max(s["wearer_backlog"] for s in dev.seen) > 3
    assert dev.status["method"] == "refit-pool" and dev.status["switches"] >= 1
    assert dev.status["flags"]["fallback"] == int(fb.sum())
    assert "switched from refit-pool to c-ekf" in err and "caught up: back from c-ekf" in err


@needs_broker
def test_kill_9_after_a_switch_stores_every_seq_once(tmp_path, broker):  # noqa: F811
    r = simulate(I2A, 20.0, 50.0, 4, motion="reaching")
    msgs = [p for _, p in messages(r.time, r.Z, I2A.channels, 10)]
    cfg = fallback_toml(tmp_path, broker.port)
    svc = start_service(cfg)
    dev = Watcher(broker.port).wait_online()
    for p in msgs[:60]:
        dev.send(p)
    wait_for(lambda: any(s.get("fallback") for s in dev.seen) and n_stored(tmp_path) >= 300, 60,
             "a switched wearer with answers stored")
    svc.send_signal(signal.SIGKILL)                # mid-drain on the fallback: no goodbye
    svc.wait(10)
    for p in msgs[60:]:                            # the broker queues these for the hub's session
        dev.send(p)
    svc = start_service(cfg)
    try:
        wait_for(lambda: n_stored(tmp_path) == len(r.time), 120, "every seq stored after the restart")
        dev.close()
    finally:
        rc, err = stop(svc)
    assert rc == 0, err
    assert "restored from the checkpoint" in err
    d = stored(tmp_path)
    assert d["seq"].tolist() == list(range(len(r.time)))
    assert d["fallback"].sum() > 0
    raw = Store(tmp_path / "store", create=False).raw_table("home1", "w1")
    assert len(raw) == len(r.time)                 # each sample once, bit for bit
    np.testing.assert_array_equal(raw.to_numpy().view("<u8"), np.column_stack([r.time, r.Z]).view("<u8"))


def test_a_switch_before_the_first_sample_is_dated_by_the_first_seq_fed():
    """A burst can put a wearer past its bound at its very first message, before the
    pipeline knows where the stream starts: fallback_since is then the first seq fed."""
    r = simulate(I2A, 2.0, 50.0, 3, motion="reaching")
    p = WearerPipeline(WearerConfig("h", "w", "I2A", "online", method="refit-filter",
                                    fallback_method="c-ekf"))
    p.switch("c-ekf")
    assert p.switched and p.fallback_since is None
    p.accept(np.arange(40, 50), r.time[:10], r.Z[:10])
    out = p.release()
    assert p.fallback_since == 40 and [s for s, _ in out] == list(range(40, 50))
    assert all(a.fallback for _, a in out)


@pytest.mark.parametrize("mode, method", [("online", "refit-filter"), ("lagged", "lag-smoother")])
def test_the_pipeline_switches_with_the_owed_answers_and_restores(mode, method):
    r = simulate(I2A, 16.0, 50.0, 3, motion="reaching")
    cfg = WearerConfig("h", "w", "I2A", mode, method=method, fallback_method="c-ekf")

    def feed(p, a, b):
        out = []
        for k in range(a, b, 10):
            p.accept(np.arange(k, k + 10), r.time[k:k + 10], r.Z[k:k + 10])
            out += p.release()
        return out

    p = WearerPipeline(cfg)
    out = feed(p, 0, 300)
    n_own = len(out)
    owed = p.switch("c-ekf")
    assert p.switched and p.method == "c-ekf" and p.fallback_since == 300 and p.switches == 1
    assert (len(owed) > 0) == (mode == "lagged")   # a lagged method's owed answers, given now
    out += owed
    before = out[-1][1].estimate.mean
    out += feed(p, 300, 500)
    # c-ekf goes on from the last answer's state (a fresh one from the prior lands far off)
    assert abs(out[300][1].estimate.mean[0] - before[0]) < 0.1, (out[300][1].estimate.mean, before)
    blob = p.snapshot()
    out += p.switch_back()
    assert not p.switched and p.method == method and p.switches == 1
    out += feed(p, 500, 800)
    seqs = [s for s, _ in out]
    assert seqs == list(range(len(seqs)))          # each seq once, in order, across both switches
    fb = np.array([a.fallback for _, a in out])
    assert not fb[:n_own].any() and fb[n_own:500].all() and not fb[500:].any()
    # a checkpoint taken while switched goes on exactly as the pipeline it was taken of
    q = WearerPipeline.restore(blob)
    again = q.switch_back() + feed(q, 500, 800)
    assert [s for s, _ in again] == seqs[500:]
    np.testing.assert_array_equal([a.estimate.mean for _, a in again], [a.estimate.mean for _, a in out[500:]])
    assert [a.fallback for _, a in again] == [False] * len(again)


def test_bad_fallback_options_stop_before_anything_starts(tmp_path, capsys):
    from limbkin.cli.main import main

    head = '[broker]\nallow_anonymous = true\n[store]\npath = "s"\n[[wearers]]\nhome="h"\nwearer="w"\n' \
           'layout="I2A"\nmode="online"\nmethod="refit-pool"\n'
    cases = {
        'fallback_method = "nope"\n': "key 'fallback_method': unknown method 'nope'",
        'fallback_method = "lag-smoother"\n': "key 'fallback_method': method 'lag-smoother' is lagged",
        'fallback_method = "refit-pool"\n': "key 'fallback_method': 'refit-pool' is the wearer's own method",
        'fallback_method = "c-ekf"\nfallback_messages = 0\n': "key 'fallback_messages': expected at least 1",
        'fallback_messages = 5\n': "key 'fallback_messages' without 'fallback_method'",
        'fallback_method = 3\n': "key 'fallback_method': expected str",
    }
    p = tmp_path / "hub.toml"
    for text, expected in cases.items():
        p.write_text(head + text)
        assert main(["serve", str(p)]) == 2, text
        err = capsys.readouterr().err
        assert err.startswith("limbkin: error: ") and expected in err and err.count("\n") == 1, err
        assert not (tmp_path / "s").exists()


def test_a_format_2_store_gains_the_fallback_column(tmp_path):
    """A store of format 2 (before ``fallback``) opens as format 3, its answers flagged 0."""
    import sqlite3

    from limbkin.service import store as hubstore

    (tmp_path / "s").mkdir()
    db = sqlite3.connect(tmp_path / "s" / "hub.db")
    db.executescript("""
    CREATE TABLE wearers (wid INTEGER PRIMARY KEY, home TEXT NOT NULL, wearer TEXT NOT NULL,
                          channels TEXT, packed INTEGER, UNIQUE (home, wearer));
    CREATE TABLE raw (wid INTEGER NOT NULL, seq INTEGER NOT NULL, n INTEGER NOT NULL,
                      data BLOB NOT NULL, UNIQUE (wid, seq));
    CREATE TABLE answers (wid INTEGER, seq INTEGER, time REAL, x BLOB, sd BLOB, n_missing INTEGER,
                          flags INTEGER, nis REAL, PRIMARY KEY (wid, seq)) WITHOUT ROWID;
    CREATE TABLE checkpoints (wid INTEGER PRIMARY KEY, seq INTEGER, state BLOB);
    INSERT INTO wearers VALUES (1, 'h', 'w', 'a,b', NULL);
    PRAGMA user_version = 2;
    """)
    x = np.arange(6.0).tobytes()
    db.executemany("INSERT INTO answers VALUES (1, ?, ?, ?, ?, 0, 1, NULL)", [(q, 0.02 * q, x, x) for q in range(5)])
    db.commit()
    db.close()
    s = Store(tmp_path / "s", create=False)
    assert s.db.execute("PRAGMA user_version").fetchone()[0] == hubstore.FORMAT == 3
    d = s.answer_table("h", "w")
    assert d["seq"].tolist() == list(range(5)) and (d["fallback"] == 0).all() and (d["flags"] == 1).all()
    assert list(d.columns)[0] == "seq" and list(d.columns)[-1] == "fallback"
    s.close()
