"""``limbkin replay``: publish a recording as a device would (demos, load tests, the
service's quick start): batches of consecutive samples, each a sample message
(:mod:`limbkin.service.wearer`) with ``seq`` counting from 0, at the recording's pace
(``speed`` 1), faster, or as fast as the broker takes them (``max``)."""
from __future__ import annotations

import json
import time
from urllib.parse import unquote, urlparse

import numpy as np

from ..errors import InputError


def parse_broker_url(url: str):
    """(host, port, username, password, tls) of ``mqtt://user:pass@host:port`` (``mqtts://``
    for TLS)."""
    u = urlparse(url)
    if u.scheme not in ("mqtt", "mqtts") or not u.hostname:
        raise InputError(f"--broker: expected mqtt://[user:password@]host[:port], got {url!r}")
    try:
        port = u.port or (8883 if u.scheme == "mqtts" else 1883)
    except ValueError:
        raise InputError(f"--broker: bad port in {url!r}") from None
    return (u.hostname, port, unquote(u.username) if u.username else None,
            unquote(u.password) if u.password else None, u.scheme == "mqtts")


def messages(time_s, Z, channels, batch: int, first_seq: int = 0):
    """(send time offset, payload) per batch of ``batch`` samples; NaN readings as null."""
    out = []
    for a in range(0, len(time_s), batch):
        b = min(len(time_s), a + batch)
        body = {"seq": list(range(first_seq + a, first_seq + b)), "time": [float(v) for v in time_s[a:b]]}
        for j, c in enumerate(channels):
            body[c] = [None if not np.isfinite(v) else float(v) for v in Z[a:b, j]]
        out.append((float(time_s[b - 1] - time_s[0]), json.dumps(body)))
    return out


def replay(recording, home: str, wearer: str, broker: str, *, speed="1", batch: int = 10,
           layout="I2A", ca_file=None, log=print) -> int:
    """Publish ``recording`` on ``limbkin/<home>/<wearer>/samples`` (QoS 1); returns the
    number of samples sent."""
    import paho.mqtt.client as mqtt

    from ..api import read_recording

    if speed != "max":
        try:
            factor = float(speed)
        except ValueError:
            factor = -1.0
        if not factor > 0:
            raise InputError(f"--speed: expected a positive number or 'max', got {speed!r}")
    rec = read_recording(recording, layout)
    host, port, user, pw, tls = parse_broker_url(broker)
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"limbkin-replay-{home}-{wearer}")
    if user:
        c.username_pw_set(user, pw)
    if tls:
        c.tls_set(ca_certs=ca_file)
    done = {}
    c.on_connect = lambda cl, u, f, rc, p: done.setdefault("rc", rc)
    try:
        c.connect(host, port, keepalive=30)
    except OSError as e:
        raise InputError(f"--broker: cannot reach {host}:{port} ({e})") from None
    c.loop_start()
    for _ in range(100):
        if "rc" in done:
            break
        time.sleep(0.05)
    rc = done.get("rc")
    if rc is None or rc.is_failure:
        c.loop_stop()
        raise InputError(f"--broker: {host}:{port} refused the connection ({rc})")
    t0 = time.monotonic()
    infos = []
    topic = f"limbkin/{home}/{wearer}/samples"
    for offset, payload in messages(rec.time, rec.Z, rec.model.channels, batch):
        if speed != "max":
            wait = t0 + offset / factor - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        infos.append(c.publish(topic, payload, qos=1))
    for i in infos:
        i.wait_for_publish(timeout=60)
    c.disconnect()
    c.loop_stop()
    log(f"published {len(rec.time)} samples of {recording} on {topic} in {len(infos)} messages")
    return len(rec.time)
