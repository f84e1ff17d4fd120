"""The hub's commands: serve, replay, store export."""
from __future__ import annotations

from .common import fmt, positive_int


def add_parsers(sub) -> dict:
    """Add this group's commands to ``sub``; returns {name: function}."""
    s = sub.add_parser("serve", help="run the home hub's service on an MQTT broker", **fmt(
        "Follow the wearers of hub.toml live: subscribe to limbkin/HOME/WEARER/samples, publish "
        "each answer on .../estimates and the state on the retained .../status, store raw samples "
        "and answers, checkpoint, until SIGINT/SIGTERM (docs/service.md)."))
    s.add_argument("config", help="hub.toml: [broker], [store], [[wearers]]")

    r = sub.add_parser("replay", help="publish a recording as a device would", **fmt(
        "Publish a recording on limbkin/HOME/WEARER/samples in batches (seq from 0), at the "
        "recording's pace or as fast as the broker takes them."))
    r.add_argument("recording", help="recording CSV (or a raw export with --layout mapping)")
    r.add_argument("--home", required=True)
    r.add_argument("--wearer", required=True)
    r.add_argument("--broker", required=True, help="mqtt://user:password@host:port (mqtts:// for TLS)")
    r.add_argument("--layout", default="I2A", help="preset or layout .toml (default I2A)")
    r.add_argument("--speed", default="1", help="1 (real time, default), a factor, or max")
    r.add_argument("--batch", type=positive_int, default=10, help="samples per message (default 10)")
    r.add_argument("--ca-file", default=None, help="CA certificate for mqtts://")

    st = sub.add_parser("store", help="read the hub's store", **fmt(
        "Read a hub store back: `limbkin store export STORE --home H --wearer W -o est.csv` "
        "writes the answers as an estimate CSV (.parquet: Parquet); --raw writes the samples as "
        "the estimator was fed them, a recording CSV with an empty row where a seq never came "
        "(`limbkin estimate` on it gives the service's answers; `batch` re-estimates it)."))
    ss = st.add_subparsers(dest="store_command", metavar="ACTION")
    ss.required = True
    ex = ss.add_parser("export", help="write a wearer's answers (or raw samples)")
    ex.add_argument("store", help="the store folder ([store] path of hub.toml)")
    ex.add_argument("--home", required=True)
    ex.add_argument("--wearer", required=True)
    ex.add_argument("--from", dest="t_from", type=float, default=None, help="first time (device s)")
    ex.add_argument("--to", dest="t_to", type=float, default=None, help="last time (device s)")
    ex.add_argument("--raw", action="store_true", help="the samples as fed to the estimator, as a recording CSV")
    ex.add_argument("-o", "--output", required=True, help=".csv or .parquet")
    return {"serve": cmd_serve, "replay": cmd_replay, "store": cmd_store}


def cmd_serve(a):
    from ..service.hub import serve

    serve(a.config)


def cmd_replay(a):
    from ..service.replay import replay

    replay(a.recording, a.home, a.wearer, a.broker, speed=a.speed, batch=a.batch, layout=a.layout,
           ca_file=a.ca_file)


def cmd_store(a):
    from pathlib import Path

    from ..errors import InputError
    from ..service.store import Store

    s = Store(a.store, create=False)
    df = s.fed_table(a.home, a.wearer) if a.raw else s.answer_table(a.home, a.wearer, a.t_from, a.t_to)
    out = Path(a.output)
    if out.parent and not out.parent.exists():
        raise InputError(f"{out}: folder {out.parent} does not exist")
    if out.suffix == ".parquet":
        df.to_parquet(out, index=False)
    else:
        # raw samples to the last bit, so that every answer can be recomputed from them
        df.to_csv(out, index=False, float_format="%.17g" if a.raw else "%.9g")
    print(f"wrote {out} ({len(df)} {'samples' if a.raw else 'answers'} of {a.home}/{a.wearer})")
