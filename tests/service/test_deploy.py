"""The shipped deployment (deploy/): its ACL, its TLS recipe and its Mosquitto configuration,
each run on a real broker (tests/service/broker.py) with paho-mqtt clients.

Negative checks ("home2 does not receive home1's samples") use a sentinel rather than a wait:
after the message that must not arrive, the same subscriber is sent one it may receive; once
that one is in, the broker has routed the first (one broker, one subscriber connection,
delivered in order), so the subscriber's inbox is complete without sleeping."""
from __future__ import annotations

import getpass
import os
import queue
import re
import shutil
import ssl
import subprocess
import threading
import time
from pathlib import Path

import paho.mqtt.client as paho
import pytest

from .broker import PASSWD, Broker, free_port, have_mosquitto

needs_mosquitto = pytest.mark.skipif(not have_mosquitto(), reason="mosquitto not installed "
                                     "(.ci/run installs it)")
needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
ACL = (DEPLOY / "limbkin.acl").read_text()
USERS = {"home1": "pw-home1", "home2": "pw-home2", "limbkin-hub": "pw-hub"}
TIMEOUT = 5.0


def paho_client(user, password, client_id, ca, connack: queue.Queue, will=None):
    """A paho 2.x client putting its CONNACK's reason code into ``connack``."""
    c = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=client_id)
    if user is not None:
        c.username_pw_set(user, password)
    if will is not None:
        c.will_set(will, '{"state": "offline"}', qos=1, retain=True)
    if ca is not None:
        c.tls_set(ca_certs=str(ca))
    c.on_connect = lambda cl, ud, flags, rc, props: connack.put(rc)
    # closed before any CONNACK (e.g. plain MQTT sent to a TLS port): a failure, not a wait
    c.on_disconnect = lambda cl, ud, flags, rc, props: connack.put(
        rc if rc.is_failure else paho.ReasonCode(paho.PacketTypes.CONNACK, "Unspecified error"))
    return c


class Client:
    """A connected paho client (network loop in a thread) collecting what it receives in
    ``inbox``; ``reason``: its CONNACK's reason code. Raises what paho's connect raises (a TLS
    handshake that fails, for one)."""

    def __init__(self, port, user=None, password=None, *, client_id, ca=None, host="127.0.0.1",
                 will=None):
        self._connack = queue.Queue()
        self.c = paho_client(user, password, client_id, ca, self._connack, will)
        self.inbox = queue.Queue()
        self._suback = queue.Queue()
        self.c.on_subscribe = lambda cl, ud, mid, rcs, props: self._suback.put(rcs)
        self.c.on_message = lambda cl, ud, m: self.inbox.put((m.topic, m.payload.decode()))
        self.c.connect(host, port, keepalive=10)       # TCP and TLS handshake: raises on failure
        self.c.loop_start()
        try:
            self.reason = self._connack.get(timeout=TIMEOUT)
        except queue.Empty:
            self.close()
            raise AssertionError("no CONNACK") from None

    @property
    def ok(self) -> bool:
        return not self.reason.is_failure

    def subscribe(self, *topics):
        self.c.subscribe([(t, 1) for t in topics])
        return self._suback.get(timeout=TIMEOUT)

    def publish(self, topic, payload, retain=False):
        info = self.c.publish(topic, payload, qos=1, retain=retain)
        info.wait_for_publish(TIMEOUT)
        assert info.is_published(), f"{topic}: no PUBACK"

    def until(self, payload):
        """Everything received up to and including ``payload`` (the sentinel)."""
        got = []
        while True:
            try:
                m = self.inbox.get(timeout=TIMEOUT)
            except queue.Empty:
                raise AssertionError(f"{payload!r} never arrived; got {got}") from None
            got.append(m)
            if m[1] == payload:
                return got

    def close(self):
        self.c.disconnect()
        self.c.loop_stop()


def connect_reason(port, user=None, password=None, *, client_id=None, ca=None, host="127.0.0.1"):
    """The CONNACK's reason code of a connection attempt (looped here, no thread to join)."""
    connack = queue.Queue()
    c = paho_client(user, password, client_id or f"probe-{user}", ca, connack)
    c.connect(host, port, keepalive=10)
    deadline = time.monotonic() + TIMEOUT
    while connack.empty() and time.monotonic() < deadline:
        c.loop(timeout=0.05)
    c.disconnect()
    assert not connack.empty(), "no CONNACK"
    return connack.get()


@pytest.fixture
def broker(tmp_path):
    b = Broker(tmp_path / "broker", users=USERS, acl=ACL)
    b.folder.mkdir()
    b.start()
    yield b
    b.stop()


@pytest.fixture
def clients(broker):
    made = []

    def make(user, name, will=None):
        c = Client(broker.port, user, USERS[user], client_id=name, will=will)
        made.append(c)
        assert c.ok, f"{user}: {c.reason}"
        return c

    yield make
    for c in made:
        c.close()


# ---- the shipped ACL (deploy/limbkin.acl, verbatim)

@needs_mosquitto
def test_a_home_reads_its_own_samples_and_not_another_homes(clients):
    own, other = clients("home1", "sub-home1"), clients("home2", "sub-home2")
    own.subscribe("limbkin/home1/#")
    # Mosquitto 2.0 grants the subscription and filters each message on delivery
    other.subscribe("limbkin/home1/#", "limbkin/home2/#")
    dev = clients("home1", "dev-home1-w1")
    dev.publish("limbkin/home1/w1/samples", "home1 secret")
    assert own.until("home1 secret") == [("limbkin/home1/w1/samples", "home1 secret")]
    clients("home2", "dev-home2-w1").publish("limbkin/home2/w1/samples", "home2 sentinel")
    assert other.until("home2 sentinel") == [("limbkin/home2/w1/samples", "home2 sentinel")]


@needs_mosquitto
def test_a_home_cannot_publish_on_another_homes_topics(clients):
    own = clients("home1", "sub-home1")
    own.subscribe("limbkin/home1/#")
    intruder = clients("home2", "dev-home2-w1")
    for kind in ("samples", "estimates", "status"):
        intruder.publish(f"limbkin/home1/w1/{kind}", f"forged {kind}")   # acknowledged, dropped
    clients("home1", "dev-home1-w1").publish("limbkin/home1/w1/samples", "genuine")
    assert own.until("genuine") == [("limbkin/home1/w1/samples", "genuine")]


@needs_mosquitto
def test_the_hub_reads_every_homes_samples_and_publishes_estimates_and_status(clients):
    # as the service connects: with its last will on a status topic
    hub = clients("limbkin-hub", "limbkin-hub", will="limbkin/home1/w1/status")
    hub.subscribe("limbkin/+/+/samples")
    clients("home1", "dev-home1-w1").publish("limbkin/home1/w1/samples", "s1")
    clients("home2", "dev-home2-w7").publish("limbkin/home2/w7/samples", "s2")
    assert hub.until("s2") == [("limbkin/home1/w1/samples", "s1"), ("limbkin/home2/w7/samples", "s2")]

    home = clients("home1", "app-home1")
    home.subscribe("limbkin/home1/#")
    hub.publish("limbkin/home1/w1/samples", "forged by the hub")          # not the hub's to write
    hub.publish("limbkin/home1/w1/estimates", "e1")
    assert home.until("e1") == [("limbkin/home1/w1/estimates", "e1")]
    hub.publish("limbkin/home1/w1/status", "online", retain=True)
    late = clients("home1", "app-home1-late")                             # retained: a late reader
    late.subscribe("limbkin/home1/+/status")
    assert late.until("online") == [("limbkin/home1/w1/status", "online")]
    watch = clients("limbkin-hub", "hub-watch")                    # the hub's user watches status
    watch.subscribe("limbkin/+/+/status")
    assert watch.until("online") == [("limbkin/home1/w1/status", "online")]


@needs_mosquitto
def test_no_credentials_or_wrong_ones_are_refused(broker):
    assert not connect_reason(broker.port, "home1", USERS["home1"]).is_failure
    for user, password in [(None, None), ("home1", "wrong"), ("home1", USERS["home2"]),
                           ("nobody", "pw-home1")]:
        reason = connect_reason(broker.port, user, password)
        assert reason.is_failure, (user, password, reason)


# ---- TLS with deploy/make-tls.sh

def make_tls(folder, *names):
    subprocess.run(["bash", str(DEPLOY / "make-tls.sh"), str(folder), *names], check=True,
                   capture_output=True)
    return folder


@needs_openssl
@needs_mosquitto
def test_tls_round_trip_with_the_recipes_ca_and_refusals(tmp_path):
    tls = make_tls(tmp_path / "tls", "127.0.0.1")            # SAN: IP 127.0.0.1 only
    other = make_tls(tmp_path / "other", "127.0.0.1")        # another CA, same name
    san = subprocess.run(["openssl", "x509", "-in", str(tls / "server.crt"), "-noout", "-ext",
                          "subjectAltName"], check=True, capture_output=True, text=True).stdout
    assert "IP Address:127.0.0.1" in san
    assert (tls / "server.key").stat().st_mode & 0o077 in (0, 0o040)  # none, or group mosquitto

    b = Broker(tmp_path / "broker", users=USERS, acl=ACL,
               tls={k: str(tls / f) for k, f in [("cafile", "ca.crt"), ("certfile", "server.crt"),
                                                  ("keyfile", "server.key")]})
    b.folder.mkdir()
    b.start()
    try:
        sub = Client(b.port, "home1", USERS["home1"], client_id="tls-sub", ca=tls / "ca.crt")
        pub = Client(b.port, "home1", USERS["home1"], client_id="tls-pub", ca=tls / "ca.crt")
        assert sub.ok and pub.ok
        sub.subscribe("limbkin/home1/#")
        pub.publish("limbkin/home1/w1/samples", "over TLS")
        assert sub.until("over TLS") == [("limbkin/home1/w1/samples", "over TLS")]
        sub.close()
        pub.close()

        with pytest.raises(ssl.SSLCertVerificationError):        # a client trusting another CA
            Client(b.port, "home1", USERS["home1"], client_id="tls-wrong-ca", ca=other / "ca.crt")
        with pytest.raises(ssl.SSLCertVerificationError):        # right CA, a name not in the SAN
            Client(b.port, "home1", USERS["home1"], client_id="tls-wrong-name", ca=tls / "ca.crt",
                   host="localhost")
        assert connect_reason(b.port, "home1", USERS["home1"]).is_failure   # plain MQTT, TLS port
    finally:
        b.stop()


# ---- the shipped mosquitto.conf, its paths and ports moved into tmp_path

class ShippedBroker(Broker):
    """A :class:`Broker` running a given configuration text instead of its own."""

    def __init__(self, folder, text, port):
        super().__init__(folder, port=port)
        self.text = text

    def config(self) -> str:
        return self.text


def rewrite(conf: str, subs) -> str:
    for old, new in subs:
        assert conf.count(old) == 1, f"deploy/mosquitto.conf: expected {old!r} once"
        conf = conf.replace(old, new)
    return conf


def test_the_shipped_limits_fit_mosquittos_parser_and_the_sizing():
    conf = (DEPLOY / "mosquitto.conf").read_text()
    values = dict(re.findall(r"^(max_\w+|autosave_interval) (\d+)$", conf, re.M))
    # Mosquitto 2.0 reads these as a C int: a larger value wraps around silently
    assert all(int(v) < 2**31 for v in values.values()), values
    assert int(values["max_queued_messages"]) >= 100 * 5 * 4 * 3600      # 100 wearers, 4 h
    assert int(values["autosave_interval"]) <= 60
    # the hub's default reorder_window (250 samples) spans the messages in flight, 10 a batch
    assert int(values["max_inflight_messages"]) * 10 <= 250
    assert re.search(r"^persistent_client_expiration \d+[hdwmy]$", conf, re.M)


def shipped_broker(tmp_path):
    """deploy/mosquitto.conf with its paths and ports moved into ``tmp_path``, its passwords
    made by deploy/make-passwords.sh for :data:`USERS`, as a stopped :class:`ShippedBroker`;
    also returns the TLS port and the recipe's certificate folder."""
    folder = tmp_path / "broker"
    (folder / "data").mkdir(parents=True)
    tls = make_tls(folder / "certs", "127.0.0.1")
    secrets = folder / "secrets"
    secrets.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    r = subprocess.run(["bash", str(DEPLOY / "make-passwords.sh"), str(folder / "limbkin.passwd"),
                        str(secrets), "home1", "home2"], capture_output=True, text=True,
                       env={**os.environ, "MOSQUITTO_PASSWD": PASSWD})
    assert r.returncode == 0, r.stderr
    shutil.copy(DEPLOY / "limbkin.acl", folder / "limbkin.acl")

    port, tls_port = free_port(), free_port()
    user = "root" if os.geteuid() == 0 else getpass.getuser()    # no drop to 'mosquitto' here
    conf = rewrite((DEPLOY / "mosquitto.conf").read_text(), [
        ("listener 1883 127.0.0.1", f"listener {port} 127.0.0.1"),
        ("#listener 8883", f"listener {tls_port} 127.0.0.1"),
        ("#cafile /etc/mosquitto/certs/", f"cafile {tls}/"),
        ("#certfile /etc/mosquitto/certs/", f"certfile {tls}/"),
        ("#keyfile /etc/mosquitto/certs/", f"keyfile {tls}/"),
        ("/etc/mosquitto/limbkin.passwd", f"{folder}/limbkin.passwd"),
        ("/etc/mosquitto/limbkin.acl", f"{folder}/limbkin.acl"),
        ("/var/lib/mosquitto/", f"{folder}/data/"),
        ("/var/log/mosquitto/mosquitto.log", f"{folder}/mosquitto.log"),
        ("/run/mosquitto/mosquitto.pid", f"{folder}/mosquitto.pid"),
        ("user mosquitto", f"user {user}"),
    ])
    settings = [ln for ln in conf.splitlines() if ln and not ln.startswith("#")]
    assert not [ln for ln in settings if re.search(r"/(etc|var|run)/", ln)], "a path left unmoved"

    return ShippedBroker(folder, conf, port), tls_port, tls


@needs_openssl
@needs_mosquitto
def test_the_shipped_configuration_runs_and_enforces_logins(tmp_path):
    b, tls_port, tls = shipped_broker(tmp_path)
    folder = b.folder
    port = b.port
    b.start()
    try:
        assert not connect_reason(port, "home1", USERS["home1"]).is_failure
        assert connect_reason(port).is_failure                              # anonymous
        assert connect_reason(port, "home1", "wrong").is_failure
        hub = Client(tls_port, "limbkin-hub", USERS["limbkin-hub"], client_id="limbkin-hub",
                     ca=tls / "ca.crt")
        home = Client(port, "home1", USERS["home1"], client_id="app-home1")
        assert hub.ok and home.ok
        home.subscribe("limbkin/home1/#")
        hub.publish("limbkin/home1/w1/estimates", "estimate over TLS")
        assert home.until("estimate over TLS") == [("limbkin/home1/w1/estimates", "estimate over TLS")]
        hub.close()
        home.close()
        assert connect_reason(tls_port, client_id="anon-tls", ca=tls / "ca.crt").is_failure
    finally:
        b.stop()
    assert (folder / "data" / "mosquitto.db").exists()          # persistence, where configured
    log = (folder / "mosquitto.log").read_text()
    assert "u'home1'" in log and "running" in log                 # log file and connection lines


class Unacked:
    """A client that takes QoS 1 deliveries the way the hub does (persistent session,
    ``manual_ack``) and acknowledges them only when told: ``got`` lists the payloads
    delivered so far, acknowledged or not."""

    def __init__(self, port, user, client_id):
        self.c = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=client_id,
                             clean_session=False, manual_ack=True)
        self.c.username_pw_set(user, USERS[user])
        self.got, self.mids, self.lock = [], [], threading.Lock()
        self.c.on_message = self._on_message
        self.c.connect("127.0.0.1", port, keepalive=10)
        self.c.loop_start()

    def _on_message(self, client, userdata, m):
        with self.lock:
            self.got.append(m.payload.decode())
            self.mids.append(m.mid)

    def settled(self, quiet=1.0) -> int:
        """The number delivered once no delivery came for ``quiet`` seconds."""
        n, since = -1, time.monotonic()
        while time.monotonic() - since < quiet:
            with self.lock:
                if len(self.got) != n:
                    n, since = len(self.got), time.monotonic()
            time.sleep(0.05)
        return n

    def ack_all_until(self, total):
        """Acknowledge every delivery, as they come, until ``total`` have come."""
        done, deadline = 0, time.monotonic() + 4 * TIMEOUT
        while done < total and time.monotonic() < deadline:
            with self.lock:
                mids = self.mids[done:]
            for mid in mids:
                self.c.ack(mid, 1)
            done += len(mids)
            time.sleep(0.01)
        return done

    def close(self):
        self.c.disconnect()
        self.c.loop_stop()


@needs_openssl
@needs_mosquitto
def test_the_shipped_inflight_limit_bounds_what_the_hub_holds_unacknowledged(tmp_path):
    """deploy/mosquitto.conf's max_inflight_messages bounds the QoS 1 messages Mosquitto
    delivers to the hub before the hub acknowledges them (manual_ack: after storing), live
    and when a backlog queued while the hub was away is replayed; then everything arrives,
    in order.  After a reconnect Mosquitto 2.0.11 sometimes first delivers again messages
    the hub had acknowledged; those are duplicates by seq, which the hub ignores
    (tests/service/test_service.py), so only new ones count against the limit."""
    limit = int(re.search(r"^max_inflight_messages (\d+)$",
                          (DEPLOY / "mosquitto.conf").read_text(), re.M).group(1))
    n = 15 * limit
    b, _, _ = shipped_broker(tmp_path)
    b.start()
    try:
        home = Client(b.port, "home1", USERS["home1"], client_id="gateway-home1")
        hub = Unacked(b.port, "limbkin-hub", "limbkin-hub")
        hub.c.subscribe("limbkin/home1/w1/samples", 1)
        assert hub.settled(0.3) == 0
        for i in range(n):                                     # live
            home.publish("limbkin/home1/w1/samples", f"live {i}")
        assert hub.settled() == limit
        assert hub.ack_all_until(n) == n
        assert hub.got == [f"live {i}" for i in range(n)]

        hub.close()                                             # a backlog while the hub is away
        for i in range(n):
            home.publish("limbkin/home1/w1/samples", f"queued {i}")
        hub = Unacked(b.port, "limbkin-hub", "limbkin-hub")
        held = hub.settled()
        new = [g for g in hub.got if g.startswith("queued")]
        assert 0 < len(new) <= limit, (held, len(new))
        assert hub.ack_all_until(n + held - len(new)) == n + held - len(new)
        assert [g for g in hub.got if g.startswith("queued")] == [f"queued {i}" for i in range(n)]
        assert set(hub.got) - {f"queued {i}" for i in range(n)} <= {f"live {i}" for i in range(n)}
        hub.close()
        home.close()
    finally:
        b.stop()


@needs_openssl
@needs_mosquitto
def test_make_passwords_keeps_given_passwords_and_refuses_bad_home_ids(tmp_path):
    script, pw, secrets = str(DEPLOY / "make-passwords.sh"), tmp_path / "passwd", tmp_path / "secrets"
    env = {**os.environ, "MOSQUITTO_PASSWD": PASSWD}
    secrets.write_text("home1:given:with-colon\n")
    for _ in range(2):                                            # a second run changes nothing
        r = subprocess.run(["bash", script, str(pw), str(secrets), "home1", "home2"],
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
    lines = secrets.read_text().splitlines()
    assert [ln.split(":")[0] for ln in lines] == ["home1", "home2", "limbkin-hub"]
    assert lines[0] == "home1:given:with-colon" and len(lines[1]) > len("home2:") + 20
    assert secrets.stat().st_mode & 0o777 == 0o600
    assert [ln.split(":")[0] for ln in pw.read_text().splitlines()] == ["home1", "home2", "limbkin-hub"]
    assert "given" not in pw.read_text()                          # hashes only
    for bad in ("limbkin-hub", "home/1", "home+", "#"):
        r = subprocess.run(["bash", script, str(pw), str(secrets), bad], capture_output=True,
                           text=True, env=env)
        assert r.returncode == 2, bad


# ---- the systemd unit

def test_the_systemd_unit(tmp_path):
    unit = (DEPLOY / "limbkin-hub.service").read_text()
    for line in ("ExecStart=/opt/limbkin/bin/limbkin serve /etc/limbkin/hub.toml", "User=limbkin",
                 "Restart=on-failure", "KillSignal=SIGTERM", "StateDirectory=limbkin"):
        assert f"\n{line}\n" in unit, line
    assert re.search(r"^After=.*\bmosquitto\.service\b", unit, re.M)
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed: the unit's syntax is not checked")
    # an executable that exists here, else verify stops at ExecStart; unknown keys are warnings
    (tmp_path / "limbkin-hub.service").write_text(
        unit.replace("ExecStart=/opt/limbkin/bin/limbkin", f"ExecStart={shutil.which('true')}"))
    r = subprocess.run(["systemd-analyze", "verify", str(tmp_path / "limbkin-hub.service")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip() and not r.stdout.strip(), r.stderr + r.stdout
