"""``limbkin serve hub.toml``: the home hub's service on an MQTT broker.

For each configured wearer the service subscribes to ``limbkin/<home>/<wearer>/samples``
(QoS 1, a persistent session under a fixed client id, so the broker queues samples while
the service is away) and publishes each answer on ``limbkin/<home>/<wearer>/estimates``
(QoS 1) and its state on the retained ``limbkin/<home>/<wearer>/status``; the service's
last will marks every status ``offline``.

Nothing is lost: a message is acknowledged to the broker only after its samples (and the
answers that became final) are committed to the store; every ``checkpoint_s`` seconds of
data the wearer's whole pipeline is checkpointed in the same transaction.  After a crash
the service restores each wearer's checkpoint and feeds it the raw samples stored since,
which gives the same answers (the store keeps each seq's answer once), then takes the
messages the broker redelivers.  A broker restart is ridden out by reconnecting with
backoff (1 s to 30 s).

Messages are processed on one worker thread in arrival order; the network thread only
queues them (and counts each wearer's).  ``SIGINT`` / ``SIGTERM``: finish the queue,
checkpoint (which also packs each wearer's last raw samples, :mod:`limbkin.service.store`),
publish ``stopped``, disconnect, exit 0.

Falling behind: the service never drops a sample.  A wearer with a ``fallback_method``
is switched to that cheaper online method when more than its ``fallback_messages`` of its
messages wait in the queue (before the next one is processed; a lagged method's owed
answers are given at once), its answers flagged ``fallback``, the switch checkpointed in
that message's transaction, logged and on its status; once none of its messages wait it
is switched back (:mod:`limbkin.service.wearer`).  Why count the wearer's own messages:
they are how late its answers are, whatever the number of wearers.
"""
from __future__ import annotations

import json
import queue
import signal
import sys
import threading
import time

import numpy as np

from ..errors import InputError
from .config import HubConfig
from .store import Store
from .wearer import MessageError, WearerPipeline, parse_samples


def topic(home, wearer, kind):
    return f"limbkin/{home}/{wearer}/{kind}"


class Wearer:
    """A configured wearer: its pipeline and bookkeeping."""

    def __init__(self, cfg, store: Store):
        self.cfg = cfg
        cp = store.checkpoint(cfg.home, cfg.wearer)
        if cp is not None:
            self.pipe = WearerPipeline.restore(cp[1])
            self.restored = cp[0]
        else:
            self.pipe = WearerPipeline(cfg)
            self.restored = None
        store.set_channels(cfg.home, cfg.wearer, self.pipe.channels)
        if cfg.fallback_method is not None:   # also against a restored pipeline's own method
            try:
                self.pipe.fallback_maker(cfg.fallback_method)
            except InputError as e:
                raise InputError(f"[[wearers]] {cfg.key}: {e} (the method its checkpoint "
                                 f"continues: {self.pipe.own[0].method})") from None
        self.last_checkpoint_time = self.pipe.last_time
        self.answered = None
        self.errors = []
        self.flag_counts = {}
        self.duplicates = 0
        self.switch_pending = False   # switched since the last checkpoint


class Hub:
    """The service (module doc)."""

    def __init__(self, cfg: HubConfig, log=None):
        import paho.mqtt.client as mqtt

        self.cfg = cfg
        self.log = log or (lambda m: print(f"limbkin serve: {m}", file=sys.stderr, flush=True))
        self.store = Store(cfg.store.path)
        self.wearers = {w.key: Wearer(w, self.store) for w in cfg.wearers}
        self.queue = queue.Queue()
        self.queued = {k: 0 for k in self.wearers}     # each wearer's messages in the queue
        self.queued_lock = threading.Lock()
        self.stopping = threading.Event()
        b = cfg.broker
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=b.client_id,
                                  clean_session=False, manual_ack=True)
        if b.username:
            self.client.username_pw_set(b.username, b.password)
        if b.tls:
            self.client.tls_set(ca_certs=b.ca_file)
        # MQTT has one will per connection: the first wearer's status; shutdown() marks all
        first = cfg.wearers[0]
        self.client.will_set(topic(first.home, first.wearer, "status"),
                             json.dumps({"state": "offline"}), qos=1, retain=True)
        self.client.reconnect_delay_set(1, 30)
        self.client.max_queued_messages_set(0)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.client.on_disconnect = self._on_disconnect
        self.connected = threading.Event()
        self.behind = False

    # ---- network thread ------------------------------------------------------------
    def _on_connect(self, client, userdata, flags, reason, props):
        if reason.is_failure:
            self.log(f"broker refused the connection: {reason}")
            return
        subs = [(topic(w.cfg.home, w.cfg.wearer, "samples"), 1) for w in self.wearers.values()]
        client.subscribe(subs)
        for w in self.wearers.values():
            self._status(w, "online")
        self.connected.set()
        self.log(f"connected to {self.cfg.broker.host}:{self.cfg.broker.port}, "
                 f"{len(subs)} wearer(s)")

    def _on_disconnect(self, client, userdata, flags, reason, props):
        self.connected.clear()
        if not self.stopping.is_set():
            self.log(f"disconnected ({reason}); reconnecting")

    def _on_message(self, client, userdata, msg):
        key = self._key(msg.topic)
        if key is not None:
            with self.queued_lock:
                self.queued[key] += 1
        self.queue.put(msg)

    def _key(self, topic_name):
        """The configured wearer ``home/wearer`` of a samples topic, or None."""
        parts = topic_name.split("/")
        key = "/".join(parts[1:3]) if len(parts) == 4 else None
        return key if key in self.wearers else None

    # ---- worker ----------------------------------------------------------------------
    def recover(self):
        """Feed each restored wearer the raw samples stored after its checkpoint."""
        for w in self.wearers.values():
            if w.restored is None:
                continue
            nxt = w.pipe.next_seq if w.pipe.next_seq is not None else -(2**62)
            seq, t, Z = self.store.raw_since(w.cfg.home, w.cfg.wearer, nxt)
            keep = np.array([s not in w.pipe.buffer for s in seq.tolist()], bool)
            if keep.any():
                w.pipe.accept(seq[keep], t[keep], Z[keep])
            answers = w.pipe.release()
            self.store.begin()
            new = self.store.add_answers(w.cfg.home, w.cfg.wearer, answers)
            self.store.commit()
            self.log(f"{w.cfg.key}: restored from the checkpoint at seq {w.restored}, "
                     f"{int(keep.sum())} stored samples re-fed, {sum(new)} answers recovered")

    def process(self, msg):
        key = self._key(msg.topic)
        w = self.wearers.get(key)
        if w is None:
            self.client.ack(msg.mid, msg.qos)
            return
        with self.queued_lock:
            self.queued[key] -= 1
            backlog = self.queued[key]                  # this wearer's messages still queued
        try:
            seq, t, Z = parse_samples(msg.payload, w.pipe.channels)
        except MessageError as e:
            w.errors = (w.errors + [f"malformed message: {e}"])[-5:]
            self.client.ack(msg.mid, msg.qos)
            self._status(w, "online")
            return
        switched = self._switch(w, backlog)
        rows = w.pipe.accept(seq, t, Z)
        w.duplicates += len(seq) - len(rows)
        answers = switched + w.pipe.release()
        if w.pipe.notes:
            w.errors = (w.errors + w.pipe.notes)[-5:]
            w.pipe.notes.clear()
        self.store.begin()
        self.store.add_raw(w.cfg.home, w.cfg.wearer, rows)
        new = self.store.add_answers(w.cfg.home, w.cfg.wearer, answers)
        lt = w.pipe.last_time
        if lt is not None and (w.last_checkpoint_time is None or w.switch_pending
                               or lt - w.last_checkpoint_time >= self.cfg.store.checkpoint_s):
            self.store.save_checkpoint(w.cfg.home, w.cfg.wearer, w.pipe.next_seq, w.pipe.snapshot())
            w.last_checkpoint_time = lt
            w.switch_pending = False
        self.store.commit()
        self.client.ack(msg.mid, msg.qos)
        fresh = [a for a, n in zip(answers, new) if n]
        if fresh:
            self._publish(w, fresh)
        self._status(w, "online")

    def _switch(self, w, backlog) -> list:
        """Switch ``w`` to its fallback method when more than ``fallback_messages`` of its
        messages are queued, back to its own once none are; the answers the switch made
        final (module doc).  A switch is checkpointed with this message's transaction,
        so that a restart after it continues with the method the answers stored were
        given by."""
        fb = w.cfg.fallback_method
        if not w.pipe.switched and fb is not None and backlog > w.cfg.fallback_messages:
            own = w.pipe.method
            out = w.pipe.switch(fb)
            self.log(f"{w.cfg.key}: {backlog} of its messages queued: switched from {own} to {fb} "
                     f"at seq {w.pipe.next_seq} (answers flagged fallback until it catches up)")
        elif w.pipe.switched and backlog == 0:
            fb = w.pipe.method
            out = w.pipe.switch_back()
            self.log(f"{w.cfg.key}: caught up: back from {fb} to {w.pipe.method} at seq {w.pipe.next_seq}")
        else:
            return []
        w.switch_pending = True
        return out

    def _publish(self, w, answers):
        from ..model.kinematics import STATE_NAMES

        out = {"seq": [int(s) for s, _ in answers], "time": [float(a.estimate.time) for _, a in answers]}
        M = np.array([a.estimate.mean for _, a in answers])
        S = np.array([a.estimate.sd for _, a in answers])
        for i, c in enumerate(STATE_NAMES):
            out[c] = M[:, i].tolist()
        for i, c in enumerate(STATE_NAMES):
            out[f"{c}_sd"] = S[:, i].tolist()
        out["n_missing"] = [int(a.estimate.n_missing) for _, a in answers]
        out["nis"] = [None if not np.isfinite(a.nis) else float(a.nis) for _, a in answers]
        out["flags"] = [int(a.flags) for _, a in answers]
        out["fallback"] = [int(a.fallback) for _, a in answers]
        for _, a in answers:
            for name in ("restart", "saturated", "rejected", "diverged", "degenerate", "floored", "jump",
                         "fallback"):
                if getattr(a, name):
                    w.flag_counts[name] = w.flag_counts.get(name, 0) + 1
        w.answered = int(answers[-1][0])
        self.client.publish(topic(w.cfg.home, w.cfg.wearer, "estimates"), json.dumps(out), qos=1)

    def _status(self, w, state):
        backlog = self.queue.qsize()
        behind = backlog > self.cfg.service.behind_messages
        if behind != self.behind:
            self.behind = behind
            self.log(f"{'falling behind' if behind else 'caught up'}: {backlog} messages queued")
        body = {"state": state, "method": w.pipe.method, "mode": w.cfg.mode,
                "last_seq_answered": w.answered, "next_seq": w.pipe.next_seq,
                "waiting": len(w.pipe.buffer), "duplicates": w.duplicates,
                "flags": w.flag_counts, "errors": w.errors, "backlog": backlog, "behind": behind,
                "wearer_backlog": self.queued.get(w.cfg.key, 0), "fallback": w.pipe.switched,
                "fallback_method": w.cfg.fallback_method, "fallback_since": w.pipe.fallback_since,
                "switches": w.pipe.switches}
        self.client.publish(topic(w.cfg.home, w.cfg.wearer, "status"), json.dumps(body), qos=1, retain=True)

    # ---- lifecycle -------------------------------------------------------------------
    def run(self) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stopping.set())
        self.recover()
        b = self.cfg.broker
        try:
            self.client.connect(b.host, b.port, keepalive=b.keepalive)
        except OSError as e:
            self.log(f"cannot reach the broker at {b.host}:{b.port} ({e}); retrying")
            self.client.connect_async(b.host, b.port, keepalive=b.keepalive)
        self.client.loop_start()
        try:
            while not self.stopping.is_set():
                try:
                    msg = self.queue.get(timeout=0.2)
                except queue.Empty:
                    continue
                self.process(msg)
            while True:                        # finish what was received
                try:
                    self.process(self.queue.get_nowait())
                except queue.Empty:
                    break
        finally:
            self.shutdown()
        return 0

    def shutdown(self):
        self.store.begin()
        for w in self.wearers.values():
            if w.pipe.next_seq is not None:
                self.store.save_checkpoint(w.cfg.home, w.cfg.wearer, w.pipe.next_seq, w.pipe.snapshot(),
                                           pack_all=True)
        self.store.commit()
        for w in self.wearers.values():
            self._status(w, "stopped")
        time.sleep(0.2)
        self.client.disconnect()
        self.client.loop_stop()
        self.store.close()
        self.log("stopped (checkpointed)")


def serve(path) -> int:
    from .config import load_config

    cfg = load_config(path)
    for w in cfg.wearers:          # a bad layout or method fails before anything starts
        try:
            WearerPipeline(w)
        except InputError as e:
            raise InputError(f"{path}: [[wearers]] {w.key}: {e}") from None
    return Hub(cfg).run()
