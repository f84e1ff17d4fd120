"""limbkin batch on a real Dask cluster: equal to limbkin estimate, chunked within the
documented overlap effect, surviving a killed worker, resuming, and on a scheduler and
workers started here (docs/fleet.md)."""
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import limbkin
from limbkin.cli.main import main
from limbkin.errors import InputError
from limbkin.fleet import COLUMNS, Store, chunks, part_files, read_parts, run_fleet
from limbkin.io import write_recording
from limbkin.model import LimbModel
from limbkin.simulate import simulate

I2A = LimbModel.preset("I2A")
STATES = ["phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]


@pytest.fixture(scope="module")
def client():
    """A real LocalCluster of 2 worker processes, 1 thread each."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            Client(c) as cl:
        yield cl


def recordings(folder, seeds, duration):
    """Simulated I2A recordings w<seed>.csv; returns their paths and the simulations."""
    out = []
    for s in seeds:
        r = simulate(I2A, duration, 50.0, seed=s)
        p = Path(folder) / f"w{s}.csv"
        write_recording(p, r.time, r.Z, r.channels)
        out.append((p, r))
    return out


def test_the_batch_line_counts_in_words():
    from limbkin.cli.common import count

    assert [count(1, "part"), count(0, "chunk"), count(17640000, "sample")] == [
        "1 part", "0 chunks", "17,640,000 samples"]


def wrap(d):
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi)


def test_unchunked_batch_equals_estimate(tmp_path, capsys):
    (a, _), (b, _) = recordings(tmp_path, (1, 2), 20)
    out = tmp_path / "out"
    assert main(["batch", str(a), str(b), "--method", "c-erpf", "--particles", "100", "--seed", "5",
                 "--workers", "2", "-o", str(out)]) == 0
    assert capsys.readouterr().out.startswith(
        f"wrote 2 parts (2,000 samples) of 2 recordings to {out} (c-erpf + layout; 2 chunks "
        "estimated, 0 already complete; 2 workers, ")
    alone = tmp_path / "alone.csv"
    assert main(["estimate", str(b), "--method", "c-erpf", "--particles", "100", "--seed", "6",
                 "-o", str(alone)]) == 0
    part = out / "wearer=w2" / "day=2000-01-01" / "part-00000.parquet"
    tab = pq.read_table(part)
    assert [(f.name, f.type) for f in tab.schema] == list(COLUMNS)
    got, csv = tab.to_pandas(), pd.read_csv(alone)
    for c in ["time", *STATES, *(f"{s}_sd" for s in STATES), "nis"]:
        # the CSV prints %.9g: the part's numbers printed so are the CSV's, digit for digit
        printed = np.array([float(f"{v:.9g}") for v in got[c]])
        np.testing.assert_array_equal(printed, csv[c].to_numpy(), err_msg=c)
    for c in ("n_missing", "flags"):
        np.testing.assert_array_equal(got[c].to_numpy(), csv[c].to_numpy())
    # and bit for bit against the product path in this process
    rec = limbkin.read_recording(b, "I2A")
    ref = limbkin.estimate(rec, "offline", method="c-erpf", n_particles=100, seed=6)
    np.testing.assert_array_equal(got[STATES].to_numpy(), ref.mean)
    start = pd.Timestamp("2000-01-01T00:00:00Z")
    assert (got["utc"] - start).dt.total_seconds().sub(got["time"]).abs().max() < 1e-6
    # the other recording had its own seed: different answers
    other = pq.read_table(out / "wearer=w1" / "day=2000-01-01" / "part-00000.parquet").to_pandas()
    assert len(other) == 1000 and not np.allclose(other["phi1"].to_numpy(), got["phi1"].to_numpy())


def test_chunked_within_the_overlap_effect(tmp_path, client):
    """c-ekf online, 4 min cut into 1-min chunks with the default 30 s warm-up: the first
    chunk is the unchunked run's; over all, at least 80 % of the samples agree within
    0.01 rad and the error against the truth is no worse by more than 0.05 rad
    (docs/fleet.md, chunk overlap)."""
    [(p, sim)] = recordings(tmp_path, (2,), 240)
    rep = run_fleet([p], "I2A", tmp_path / "out", mode="online", method="c-ekf", chunk_s=60.0,
                    client=client)
    assert (rep.computed, rep.parts, rep.samples) == (4, 4, 12000)
    got = read_parts(tmp_path / "out")
    assert list(got["time"]) == list(sim.time)      # every sample once, in order
    whole = limbkin.estimate(limbkin.read_recording(p, "I2A"), "online", method="c-ekf")
    np.testing.assert_array_equal(got[STATES].to_numpy()[:3000], whole.mean[:3000])
    d = np.maximum(wrap(got["phi1"] - whole.mean[:, 0]), wrap(got["phi2"] - whole.mean[:, 3]))
    assert (d < 0.01).mean() >= 0.80
    err_c = wrap(got[["phi1", "phi2"]].to_numpy() - sim.truth[:, [0, 3]]).mean()
    err_w = wrap(whole.mean[:, [0, 3]] - sim.truth[:, [0, 3]]).mean()
    assert err_c <= err_w + 0.05


def test_chunks_cover_every_sample_once():
    t = np.arange(0, 250, 0.02)
    for mode in ("online", "offline"):
        cs = chunks(t, mode, chunk_s=60, overlap_s=30, seed=3)
        keep = np.concatenate([np.arange(len(t))[c.keep] for c in cs])
        assert np.array_equal(keep, np.arange(len(t)))
        assert cs[0].seed == 3 and len({c.seed for c in cs}) == len(cs)
        assert cs[1].run.start == np.searchsorted(t, 30.0)
        after = np.searchsorted(t, t[cs[1].keep.stop - 1] + 30, "right")
        assert cs[1].run.stop == (cs[1].keep.stop if mode == "online" else after)


def test_days_and_unix_time(tmp_path, client):
    """A recording across midnight goes to two day partitions; UNIX-stamped time is UTC."""
    [(p, sim)] = recordings(tmp_path, (3,), 20)
    rep = run_fleet([p], "I2A", tmp_path / "a", method="c-ekf", start="2024-03-01T23:59:50Z",
                    wearer="home-7", client=client)
    days = sorted(f.parent.name for f in part_files(tmp_path / "a"))
    assert rep.parts == 2 and days == ["day=2024-03-01", "day=2024-03-02"]
    assert sum(pq.read_metadata(f).num_rows for f in part_files(tmp_path / "a")) == 1000
    q = tmp_path / "unix.csv"
    frame = pd.DataFrame(sim.Z, columns=list(sim.channels))
    frame.insert(0, "time", sim.time + 1.7e9)
    frame.to_csv(q, index=False, float_format="%.6f")
    run_fleet([q], "I2A", tmp_path / "b", method="c-ekf", client=client)
    got = read_parts(tmp_path / "b")
    assert got["utc"].iloc[0] == pd.Timestamp(1.7e9, unit="s", tz="UTC")
    assert set(got["wearer"]) == {"unix"}


def test_rerun_skips_complete_and_redoes_a_truncated_part(tmp_path, client):
    paths = [p for p, _ in recordings(tmp_path, (1, 2), 120)]
    out = tmp_path / "out"
    kw = dict(method="c-ekf", mode="online", chunk_s=30.0, client=client)
    first = run_fleet(paths, "I2A", out, **kw)
    assert (first.computed, first.skipped) == (8, 0)
    files = part_files(out)
    before = {f: (f.read_bytes(), f.stat().st_mtime_ns) for f in files}
    again = run_fleet(paths, "I2A", out, **kw)
    assert (again.computed, again.skipped) == (0, 8)
    assert all(f.stat().st_mtime_ns == before[f][1] for f in files)
    bad = files[3]
    bad.write_bytes(before[bad][0][: len(before[bad][0]) // 2])       # truncated
    flipped = files[5]
    data = bytearray(before[flipped][0])
    data[len(data) // 2] ^= 0xFF                                      # same size, corrupt
    flipped.write_bytes(bytes(data))
    third = run_fleet(paths, "I2A", out, **kw)
    assert (third.computed, third.skipped) == (2, 6)
    assert all(f.read_bytes() == before[f][0] for f in files)
    assert all(f.stat().st_mtime_ns == before[f][1] for f in files if f not in (bad, flipped))
    with pytest.raises(InputError, match="method"):
        run_fleet(paths, "I2A", out, **{**kw, "method": "ekf"})


def test_a_killed_worker_does_not_lose_a_chunk(tmp_path, client):
    """A worker process killed (SIGKILL) while it estimates: its chunks run again elsewhere
    and the output equals that of an undisturbed run."""
    paths = [p for p, _ in recordings(tmp_path, (4, 5), 60)]
    kw = dict(method="c-erpf", n_particles=1000, mode="online", chunk_s=20.0, client=client)
    calm = run_fleet(paths, "I2A", tmp_path / "calm", **kw)
    pids = client.run(os.getpid)
    result, killed = {}, []

    def go():
        result["report"] = run_fleet(paths, "I2A", tmp_path / "out", **kw)

    th = threading.Thread(target=go)
    th.start()
    deadline = time.monotonic() + 60
    while not killed and time.monotonic() < deadline and th.is_alive():
        done = len(Store(tmp_path / "out").parts) if (tmp_path / "out" / "manifest.json").exists() else 0
        busy = [w for w, keys in client.processing().items() if keys]
        if done >= 1 and busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])
        time.sleep(0.05)
    th.join(120)
    assert killed, "no worker was busy to kill"
    assert result["report"].computed == calm.computed == 6
    assert set(client.run(os.getpid).values()) != set(pids.values())     # the nanny restarted it
    calm_parts, parts = part_files(tmp_path / "calm"), part_files(tmp_path / "out")
    assert [f.relative_to(tmp_path / "out") for f in parts] == \
        [f.relative_to(tmp_path / "calm") for f in calm_parts]
    store = Store(tmp_path / "out")
    for f, g in zip(parts, calm_parts):
        a, b = pq.read_table(f).to_pandas(), pq.read_table(g).to_pandas()
        pd.testing.assert_frame_equal(a, b, check_exact=True, obj=str(f))
        e = store.parts[str(f.relative_to(tmp_path / "out"))]
        assert e["complete"] and e["rows"] == pq.read_metadata(f).num_rows


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_on_a_dask_scheduler_and_workers_started_here(tmp_path):
    paths = [p for p, _ in recordings(tmp_path, (1, 2), 20)]
    dask = Path(sys.executable).with_name("dask")
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **quiet)]
    try:
        procs.append(subprocess.Popen([str(dask), "worker", addr, "--nworkers", "2", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard"], **quiet))
        assert main(["batch", *map(str, paths), "--method", "c-erpf", "--particles", "100",
                     "--seed", "3", "--scheduler", addr, "-o", str(tmp_path / "remote")]) == 0
    finally:
        for p in reversed(procs):       # each in its own session: its group is it and its children
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(20)
    got = read_parts(tmp_path / "remote")
    for k, path in enumerate(paths):
        ref = limbkin.estimate(limbkin.read_recording(path, "I2A"), method="c-erpf", n_particles=100,
                               seed=3 + k)
        rows = got[got["wearer"] == path.stem]
        np.testing.assert_array_equal(rows[STATES].to_numpy(), ref.mean)
        np.testing.assert_array_equal(rows["flags"].to_numpy(), ref.health.flags)


@pytest.mark.parametrize("args, expect", [
    (["missing.csv"], "missing.csv: file not found"),
    (["REC", "--layout", "XYZ"], "unknown layout 'XYZ'"),
    (["REC", "--scheduler", "tcp://no host"], "--scheduler tcp://no host: cannot connect"),
    (["REC", "--wearer", "a/b"], "wearer ID 'a/b'"),
    (["REC", "--start", "yesterday"], "--start: expected an ISO 8601 time"),
])
def test_bad_input_gives_one_line_and_status_2(tmp_path, args, expect):
    [(rec, _)] = recordings(tmp_path, (1,), 3)
    args = [str(rec) if a == "REC" else a for a in args]
    p = subprocess.run([sys.executable, "-m", "limbkin", "batch", *args, "-o", "out"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert expect in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0


def test_a_scheduler_nobody_runs_is_an_input_error(tmp_path):
    [(rec, _)] = recordings(tmp_path, (1,), 3)
    with pytest.raises(InputError, match="cannot connect"):
        run_fleet([rec], "I2A", tmp_path / "out", scheduler=f"tcp://127.0.0.1:{free_port()}",
                  connect_timeout=1.0)
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_one_wearers_daily_files_go_under_that_wearer(tmp_path, client):
    """--wearer with a file per day (UNIX time): one wearer folder, each day's parts named
    by their file, every sample once; a rerun with a third day computes only its chunks;
    files that overlap in time (in one run, or with the files an earlier run wrote for the
    wearer), and a file first run as its wearer's only one, are refused by name; a
    wearer's files need distinct stems."""
    files = []
    for k, day in enumerate(("2024-03-01", "2024-03-02", "2024-03-03")):
        r = simulate(I2A, 20.0, 50.0, seed=20 + k)
        p = tmp_path / f"{day}.csv"
        frame = pd.DataFrame(r.Z, columns=list(r.channels))
        frame.insert(0, "time", r.time + pd.Timestamp(day + "T08:00:00Z").timestamp())
        frame.to_csv(p, index=False, float_format="%.6f")
        files.append(p)
    out = tmp_path / "out"
    kw = dict(method="c-ekf", wearer="w1", client=client)
    first = run_fleet(files[:2], "I2A", out, **kw)
    assert (first.computed, first.parts, first.samples) == (2, 2, 2000)
    got = sorted(str(f.relative_to(out)) for f in part_files(out))
    assert got == ["wearer=w1/day=2024-03-01/part-2024-03-01-00000.parquet",
                   "wearer=w1/day=2024-03-02/part-2024-03-02-00000.parquet"]
    more = run_fleet(files, "I2A", out, **kw)
    assert (more.computed, more.skipped) == (1, 2)
    rows = read_parts(out)
    assert set(rows["wearer"]) == {"w1"} and len(rows) == 3000 and rows["utc"].is_unique
    # the same samples under a second name: refused before anything runs
    twin = tmp_path / "again.csv"
    twin.write_bytes(files[0].read_bytes())
    with pytest.raises(InputError, match="overlap those of .*2024-03-01.csv"):
        run_fleet([files[0], twin], "I2A", tmp_path / "o2", **kw)
    # ... and in a later run into the same folder, by name, nothing written
    before = (out / "manifest.json").read_bytes()
    with pytest.raises(InputError, match="again.csv: its samples .*overlap those of .*2024-03-01.csv"
                                         ".*written to .* by an earlier run"):
        run_fleet([twin], "I2A", out, **kw)
    assert (out / "manifest.json").read_bytes() == before
    # a rerun naming the same files by another path resumes: nothing computed again
    again = run_fleet([Path(os.path.relpath(f)) for f in files], "I2A", out, **kw)
    assert (again.computed, again.skipped) == (0, 3)
    # a store whose parts of a file were named part-<chunk> under --wearer (as limbkin named
    # them before a wearer could have several files): refused, not written twice
    old = tmp_path / "o3"
    run_fleet([files[0]], "I2A", old, method="c-ekf", wearer="2024-03-01", client=client)
    doc = json.loads((old / "manifest.json").read_text())
    doc["parts"] = {rel.replace("wearer=2024-03-01", "wearer=w1"): {**e, "wearer": "w1"}
                    for rel, e in doc["parts"].items()}
    (old / "manifest.json").write_text(json.dumps(doc))
    (old / "wearer=2024-03-01").rename(old / "wearer=w1")
    with pytest.raises(InputError, match="as part-00000.parquet, this run names its parts part-2024-03-01-<chunk>"):
        run_fleet([files[0]], "I2A", old, **kw)
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "2024-03-01.csv").write_bytes(files[1].read_bytes())
    with pytest.raises(InputError, match="distinct file stems"):
        run_fleet([files[0], sub / "2024-03-01.csv"], "I2A", tmp_path / "o4", **kw)
