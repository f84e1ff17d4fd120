"""Reference kinematics on synthetic motion capture with known angles."""
import numpy as np
import pytest

from limbkin.model import wrap_angle
from limbkin.reference import (angles_from_markers, angles_from_quaternions, fill_short_gaps,
                               kinematics, time_offset)


def rot(axis, ang):
    """Rotation matrices (T, 3, 3) about unit ``axis`` by angles ``ang`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    ang = np.atleast_1d(ang)
    return np.eye(3) + np.sin(ang)[:, None, None] * K + (1 - np.cos(ang))[:, None, None] * (K @ K)


def quat(axis, ang):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.column_stack([np.cos(ang / 2), np.outer(np.sin(ang / 2), a)])


T = 400
t = np.arange(T) / 100.0
PHI1 = 0.6 + 0.5 * np.sin(2 * np.pi * 0.7 * t)
PHI2 = 0.9 + 0.6 * np.sin(2 * np.pi * 1.1 * t + 0.4)


def test_markers_in_a_tilted_plane_with_a_moving_shoulder():
    rng = np.random.default_rng(0)
    # sagittal plane of the lab: x forward, z up; then turn the body 30 deg about z and
    # tilt the arm's plane 10 deg: the PCA must find it
    R = rot([0, 0, 1], np.radians(30))[0] @ rot([1, 0, 0], np.radians(10))[0]
    fwd, down = R @ [1.0, 0, 0], R @ [0, 0, -1.0]
    L1, L2 = 0.30, 0.27
    S = np.column_stack([0.8 * t, 0.05 * np.sin(3 * t), 1.4 + 0.02 * np.sin(5 * t)])  # walking
    dir1 = np.outer(np.sin(PHI1), fwd) + np.outer(np.cos(PHI1), down)
    th = PHI1 + PHI2
    dir2 = np.outer(np.sin(th), fwd) + np.outer(np.cos(th), down)
    E = S + L1 * dir1
    W = E + L2 * dir2
    W = W + rng.normal(scale=0.001, size=W.shape)      # 1 mm marker noise
    E[100:104] = np.nan                                  # a short gap
    p1, p2, info = angles_from_markers(S, E, W)
    ok = np.isfinite(p1)
    assert ok.all() and info["filled"] == 4
    # the plane is tilted 10 deg from vertical, so the projected gravity is within cos(10)
    assert np.max(np.abs(wrap_angle(p1 - PHI1))) < 0.02
    assert np.max(np.abs(wrap_angle(p2 - PHI2))) < 0.03
    assert abs(abs(info["normal"] @ (R @ [0, 1.0, 0])) - 1) < 1e-3


def test_quaternion_hinge_angles_with_estimated_axis():
    axis = np.array([0.1, -0.2, 1.0])
    axis /= np.linalg.norm(axis)
    q1 = quat(axis, PHI1)
    q2 = np.array([np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]],
                                   a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])
                   for a, b in zip(q1, quat(axis, PHI2))])      # q2 = q1 * rel
    q1[50] = 0.0                                                  # an invalid sample
    q2[51] = np.nan
    p1, p2, info = angles_from_quaternions(q1, q2)
    assert info["invalid"] == 2 and info["filled"] == 2
    assert abs(abs(info["axis"] @ axis) - 1) < 1e-6
    sign = np.sign(info["axis"] @ axis)
    np.testing.assert_allclose(wrap_angle(sign * p1 - (PHI1 - PHI1[0])), 0, atol=2e-3)
    np.testing.assert_allclose(wrap_angle(sign * p2 - (PHI2 - PHI2[0])), 0, atol=2e-3)


def test_kinematics_differentiates_the_angles():
    X = kinematics(PHI1, PHI2, 100.0)
    om = 0.5 * 2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * t)
    np.testing.assert_allclose(X[20:-20, 1], om[20:-20], atol=0.02)
    al = -0.6 * (2 * np.pi * 1.1) ** 2 * np.sin(2 * np.pi * 1.1 * t + 0.4)
    np.testing.assert_allclose(X[20:-20, 5], al[20:-20], atol=0.3)


def test_time_offset_recovered_on_a_synthetic_pair():
    rng = np.random.default_rng(3)
    rate = 50.0
    tt = np.arange(2000) / rate
    a = np.convolve(rng.normal(size=2000), np.ones(8) / 8, mode="same")
    shift = 0.137                                              # seconds, not a whole sample
    b = np.interp(tt - shift, tt, a) + rng.normal(scale=0.05, size=2000)
    off, r = time_offset(a, b, rate, max_lag_s=1.0)
    assert abs(off - shift) < 0.2 / rate and r > 0.8


def test_fill_short_gaps_leaves_long_ones():
    x = np.arange(30.0)
    x[5:7] = np.nan
    x[10:25] = np.nan
    y, filled, left = fill_short_gaps(x, 5)
    assert filled == 2 and left == 15
    np.testing.assert_allclose(y[5:7], [5, 6])
    assert np.isnan(y[10:25]).all()


def test_reference_commands_on_synthetic_files(tmp_path):
    import json

    import pandas as pd

    from limbkin.cli.main import main
    from limbkin.io import read_states

    # BIDS motion TSV with its JSON: markers in a sagittal plane (x forward, z up)
    S = np.column_stack([np.zeros(T), np.zeros(T), np.full(T, 1.4)])
    E = S + 0.3 * np.column_stack([np.sin(PHI1), np.zeros(T), -np.cos(PHI1)])
    th = PHI1 + PHI2
    W = E + 0.25 * np.column_stack([np.sin(th), np.zeros(T), -np.cos(th)])
    cols = {}
    for name, P in (("rSho", S), ("rElbl", E), ("rWrr", W)):
        for k, ax in enumerate("xyz"):
            cols[f"{name}_POS_{ax}"] = P[:, k]
    tsv = tmp_path / "sub-01_task-x_tracksys-omc_motion.tsv"
    pd.DataFrame(cols).to_csv(tsv, sep="\t", index=False)
    (tmp_path / "sub-01_task-x_tracksys-omc_motion.json").write_text(json.dumps({"SamplingFrequency": 100.0}))
    out = tmp_path / "truth.csv"
    assert main(["reference", "markers", str(tsv), "--shoulder", "rSho", "--elbow", "rElbl",
                 "--wrist", "rWrr", "--rate", "50", "-o", str(out)]) == 0
    tt, X, _ = read_states(out)
    assert len(tt) == 200 and tt[1] == pytest.approx(0.02)
    np.testing.assert_allclose(X[:, 0], PHI1[::2], atol=1e-6)
    np.testing.assert_allclose(X[:, 3], PHI2[::2], atol=1e-6)
    # quaternion tables, ';'-separated with two header rows, as the RepoIMU export
    q1, rel = quat([0, 0, 1], PHI1), quat([0, 0, 1], PHI2)
    q2 = np.column_stack([q1[:, 0] * rel[:, 0] - q1[:, 3] * rel[:, 3], np.zeros(T), np.zeros(T),
                          q1[:, 0] * rel[:, 3] + q1[:, 3] * rel[:, 0]])
    for name, q in (("s1.csv", q1), ("s2.csv", q2)):
        lines = ["Time;Orientation;;;", ";W;X;Y;Z"] + [";".join(f"{v:.12g}" for v in [ti, *qi]) for ti, qi in zip(t, q)]
        (tmp_path / name).write_text("\n".join(lines) + "\n")
    out2 = tmp_path / "truth2.csv"
    assert main(["reference", "quaternions", str(tmp_path / "s1.csv"), str(tmp_path / "s2.csv"),
                 "--delimiter", ";", "--header-rows", "2", "--axis", "0,0,1", "-o", str(out2)]) == 0
    tt, X, _ = read_states(out2)
    np.testing.assert_allclose(X[:, 0], PHI1 - PHI1[0], atol=1e-6)
    np.testing.assert_allclose(X[:, 3], PHI2 - PHI2[0], atol=1e-6)


def test_c3d_round_trip_through_the_c3d_library(tmp_path):
    import c3d

    from limbkin.cli.main import main
    from limbkin.io import read_states
    from limbkin.reference.readers import read_c3d

    S = np.column_stack([np.zeros(T), np.zeros(T), np.full(T, 1400.0)])      # mm, as C3D files
    E = S + 300 * np.column_stack([np.sin(PHI1), np.zeros(T), -np.cos(PHI1)])
    th = PHI1 + PHI2
    W = E + 250 * np.column_stack([np.sin(th), np.zeros(T), -np.cos(th)])
    w = c3d.Writer(point_rate=100.0)
    for k in range(T):
        pts = np.zeros((3, 5))
        pts[:, :3] = [S[k], E[k], W[k]]
        if k == 7:
            pts[1, 3] = -1.0                                             # elbow not seen
        w.add_frames([(pts, np.array([]))])
    w.set_point_labels(["SHO", "ELB", "WRI"])
    path = tmp_path / "arm.c3d"
    with open(path, "wb") as fh:
        w.write(fh)
    t_, pts = read_c3d(path)
    assert t_[1] == pytest.approx(0.01) and set(pts) == {"SHO", "ELB", "WRI"}
    np.testing.assert_allclose(pts["WRI"][3], W[3], rtol=1e-5)
    assert np.isnan(pts["ELB"][7]).all()
    out = tmp_path / "truth.csv"
    assert main(["reference", "markers", str(path), "--shoulder", "SHO", "--elbow", "ELB",
                 "--wrist", "WRI", "-o", str(out)]) == 0
    _, X, _ = read_states(out)
    np.testing.assert_allclose(X[:, 0], PHI1, atol=1e-3)       # the gap at frame 7 filled
    np.testing.assert_allclose(np.delete(X[:, 0], 7), np.delete(PHI1, 7), atol=1e-6)
