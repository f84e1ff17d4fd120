"""The hub's configuration file (``hub.toml``), read strictly: an unknown key, a missing
key or a bad value is one :class:`~limbkin.errors.InputError` naming the key, and nothing
starts.

```toml
[broker]
host = "127.0.0.1"
port = 1883
username = "limbkin-hub"
password = "..."            # or password_file = "..."
tls = false                 # true: ca_file = "..." (optional, else the system's CAs)
allow_anonymous = false     # true: connect without credentials
client_id = "limbkin-hub"   # the persistent session's identity (default)

[store]
path = "hub-data"           # a folder, created if absent (hub.db inside)
checkpoint_s = 5.0          # seconds of data between checkpoints of each wearer

[service]                   # optional
behind_messages = 100       # messages queued in the service beyond which it reports "behind"

[[wearers]]
home = "home1"
wearer = "w1"
layout = "I2A"              # a preset or a layout .toml
mode = "online"             # online | lagged
# method, transition, seed, reorder_window: optional
# fallback_method = "c-ekf"  # switch to it while more than fallback_messages of this
# fallback_messages = 100    #   wearer's messages are queued; back once none are
```
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


@dataclass(frozen=True)
class BrokerConfig:
    host: str = "127.0.0.1"
    port: int = 1883
    username: str | None = None
    password: str | None = None
    tls: bool = False
    ca_file: str | None = None
    allow_anonymous: bool = False
    client_id: str = "limbkin-hub"
    keepalive: int = 30


@dataclass(frozen=True)
class StoreConfig:
    path: str
    checkpoint_s: float = 5.0


@dataclass(frozen=True)
class ServiceConfig:
    """How the service reports load: ``behind_messages`` queued messages (of all wearers)
    beyond which every status says ``behind``."""

    behind_messages: int = 100


@dataclass(frozen=True)
class WearerConfig:
    home: str
    wearer: str
    layout: str
    mode: str
    method: str | None = None
    transition: str | None = None
    seed: int = 0
    reorder_window: int = 250       # samples held back to put late ones in order
    #: the cheaper online method the wearer switches to while more than
    #: ``fallback_messages`` of its messages are queued in the service (None: never)
    fallback_method: str | None = None
    fallback_messages: int = 100

    @property
    def key(self) -> str:
        return f"{self.home}/{self.wearer}"


@dataclass(frozen=True)
class HubConfig:
    broker: BrokerConfig
    store: StoreConfig
    wearers: tuple
    source: str = ""
    service: ServiceConfig = ServiceConfig()


def _check_keys(table: dict, allowed: dict, required: set, where: str, path):
    for k in table:
        if k not in allowed:
            raise InputError(f"{path}: {where}: unknown key '{k}' (expected {', '.join(allowed)})")
    for k in sorted(required):
        if k not in table:
            raise InputError(f"{path}: {where}: key '{k}' missing")
    for k, v in table.items():
        want = allowed[k]
        ok = (isinstance(v, want) and not (want is int and isinstance(v, bool))) if want is not float \
            else (isinstance(v, (int, float)) and not isinstance(v, bool))
        if not ok:
            raise InputError(f"{path}: {where}: key '{k}': expected {want.__name__}, got {v!r}")


def _name(v, key, where, path):
    if not v or not set(v) <= NAME_OK:
        raise InputError(f"{path}: {where}: key '{key}': expected letters, digits, '_', '-' or '.' "
                         f"(an MQTT topic level), got {v!r}")
    return v


def load_config(path) -> HubConfig:
    """Read and check ``hub.toml`` (module doc); relative paths are taken from its folder."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a valid TOML file ({e})") from None
    _check_keys(raw, {"broker": dict, "store": dict, "service": dict, "wearers": list},
                {"broker", "store", "wearers"}, "top level", path)
    sv = raw.get("service", {})
    _check_keys(sv, {"behind_messages": int}, set(), "[service]", path)
    service = ServiceConfig(sv.get("behind_messages", 100))
    if service.behind_messages < 1:
        raise InputError(f"{path}: [service]: key 'behind_messages': expected at least 1, got "
                         f"{service.behind_messages}")
    b = raw["broker"]
    _check_keys(b, {"host": str, "port": int, "username": str, "password": str, "password_file": str,
                    "tls": bool, "ca_file": str, "allow_anonymous": bool, "client_id": str,
                    "keepalive": int}, set(), "[broker]", path)
    password = b.get("password")
    if "password_file" in b:
        if password is not None:
            raise InputError(f"{path}: [broker]: give 'password' or 'password_file', not both")
        pf = (path.parent / b["password_file"]).expanduser()
        try:
            password = pf.read_text().strip()
        except OSError as e:
            raise InputError(f"{path}: [broker]: key 'password_file': cannot read {pf} ({e.strerror})") from None
    anonymous = b.get("allow_anonymous", False)
    if not anonymous and not (b.get("username") and password):
        raise InputError(f"{path}: [broker]: keys 'username' and 'password' (or 'password_file') missing: "
                         "the service does not connect without credentials unless allow_anonymous = true")
    if not 0 < b.get("port", 1883) < 65536:
        raise InputError(f"{path}: [broker]: key 'port': expected 1-65535, got {b['port']}")
    ca = b.get("ca_file")
    if ca is not None:
        ca = str((path.parent / ca).expanduser())
        if not Path(ca).exists():
            raise InputError(f"{path}: [broker]: key 'ca_file': {ca} not found")
    broker = BrokerConfig(b.get("host", "127.0.0.1"), b.get("port", 1883), b.get("username"), password,
                          b.get("tls", False), ca, anonymous, b.get("client_id", "limbkin-hub"),
                          b.get("keepalive", 30))
    s = raw["store"]
    _check_keys(s, {"path": str, "checkpoint_s": float}, {"path"}, "[store]", path)
    cp = float(s.get("checkpoint_s", 5.0))
    if not (math.isfinite(cp) and cp > 0):
        raise InputError(f"{path}: [store]: key 'checkpoint_s': expected a positive number, got {cp}")
    store = StoreConfig(str((path.parent / s["path"]).expanduser()), cp)
    if not raw["wearers"]:
        raise InputError(f"{path}: [[wearers]]: at least one wearer expected")
    wearers, seen = [], set()
    for i, w in enumerate(raw["wearers"]):
        where = f"[[wearers]] #{i + 1}"
        if not isinstance(w, dict):
            raise InputError(f"{path}: {where}: expected a table")
        _check_keys(w, {"home": str, "wearer": str, "layout": str, "mode": str, "method": str,
                        "transition": str, "seed": int, "reorder_window": int, "fallback_method": str,
                        "fallback_messages": int},
                    {"home", "wearer", "layout", "mode"}, where, path)
        _name(w["home"], "home", where, path)
        _name(w["wearer"], "wearer", where, path)
        if w["mode"] not in ("online", "lagged"):
            raise InputError(f"{path}: {where}: key 'mode': expected 'online' or 'lagged', got {w['mode']!r}")
        layout = w["layout"]
        if layout.lower().endswith(".toml"):
            layout = str((path.parent / layout).expanduser())
        wc = WearerConfig(w["home"], w["wearer"], layout, w["mode"], w.get("method"), w.get("transition"),
                          w.get("seed", 0), w.get("reorder_window", 250), w.get("fallback_method"),
                          w.get("fallback_messages", 100))
        if wc.reorder_window < 1:
            raise InputError(f"{path}: {where}: key 'reorder_window': expected at least 1 sample")
        if wc.fallback_messages < 1:
            raise InputError(f"{path}: {where}: key 'fallback_messages': expected at least 1 message, "
                             f"got {wc.fallback_messages}")
        if "fallback_messages" in w and wc.fallback_method is None:
            raise InputError(f"{path}: {where}: key 'fallback_messages' without 'fallback_method': "
                             f"name the method to switch to")
        if wc.key in seen:
            raise InputError(f"{path}: {where}: home '{wc.home}', wearer '{wc.wearer}' appears twice")
        seen.add(wc.key)
        wearers.append(wc)
    return HubConfig(broker, store, tuple(wearers), str(path), service)
