"""Figures: estimated kinematics with +-sigma bands (paper Figs. 5 and 8), and the geometry.

matplotlib with the non-interactive Agg backend (no screen needed).
"""
from __future__ import annotations

import numpy as np

from .model.kinematics import STATE_NAMES, joint_positions

_LABELS = {"phi": ("angle", "rad"), "omega": ("angular velocity", "rad/s"),
           "alpha": ("angular acceleration", "rad/s$^2$")}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_estimate(path, time, mean, sd=None, truth=None, title=None, truth_time=None):
    """3 x 2 panels (angle / velocity / acceleration x segment 1 / segment 2).

    Each panel: the estimate, its +-1 sd band (dark) and +-2 sd band (light), and the truth
    (black dashed) when given.
    """
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(12, 8.5), sharex=True)
    for j, name in enumerate(STATE_NAMES):
        row, col = j % 3, j // 3
        ax = axes[row, col]
        kind = name.rstrip("12")
        m = mean[:, j]
        if sd is not None:
            s = sd[:, j]
            ax.fill_between(time, m - 2 * s, m + 2 * s, color="tab:blue", alpha=0.15, lw=0,
                            label="±2σ")
            ax.fill_between(time, m - s, m + s, color="tab:blue", alpha=0.35, lw=0, label="±1σ")
        ax.plot(time, m, color="tab:blue", lw=1.0, label="estimate")
        if truth is not None:
            tt = time if truth_time is None else truth_time
            ax.plot(tt, truth[:, j], "k--", lw=0.9, label="truth")
        what, unit = _LABELS[kind]
        seg = "segment 1 (upper arm)" if col == 0 else "segment 2 (forearm, rel.)"
        ax.set_title(f"{name}: {what}, {seg}", fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        if row == 2:
            ax.set_xlabel("time [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=2)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_geometry(path, upper_length=0.30, forearm=0.30, phi1=0.6, phi2=0.9,
                  sensors=((2, 0.10, "acc21"), (2, 0.25, "acc22"), (1, 0.10, "acc11"), (1, 0.25, "acc12"))):
    """The 2-link chain of paper Fig. 1 with the conventions of limbkin."""
    plt = _plt()
    x = np.array([phi1, 0, 0, phi2, 0, 0])
    elbow, wrist = (p[0] for p in joint_positions(x, upper_length, forearm))
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.plot([0, elbow[0], wrist[0]], [0, elbow[1], wrist[1]], "-o", color="0.25", lw=5, ms=9)
    ax.plot([0, 0], [0, -0.33], ":", color="0.5")
    e1 = elbow / np.linalg.norm(elbow)
    ax.plot([elbow[0], elbow[0] + 0.2 * e1[0]], [elbow[1], elbow[1] + 0.2 * e1[1]], ":", color="0.5")
    a = np.linspace(0, phi1, 30)
    ax.plot(0.09 * np.sin(a), -0.09 * np.cos(a), color="tab:red")
    ax.text(0.03, -0.15, "φ1", color="tab:red", fontsize=13)
    b = np.linspace(phi1, phi1 + phi2, 30)
    ax.plot(elbow[0] + 0.07 * np.sin(b), elbow[1] - 0.07 * np.cos(b), color="tab:red")
    ax.text(elbow[0] + 0.03, elbow[1] - 0.11, "φ2", color="tab:red", fontsize=13)
    for seg, d, name in sensors:
        ang = phi1 if seg == 1 else phi1 + phi2
        base = np.zeros(2) if seg == 1 else elbow
        ex = np.array([np.sin(ang), -np.cos(ang)])
        ey = np.array([np.cos(ang), np.sin(ang)])
        p = base + d * ex
        ax.plot(*p, "s", color="tab:green", ms=10)
        ax.annotate("", p + 0.09 * ex + 0.012 * ey, p + 0.012 * ey,
                    arrowprops=dict(arrowstyle="-|>", color="darkgreen", lw=1.5))
        ax.annotate("", p + 0.06 * ey, p, arrowprops=dict(arrowstyle="->", color="tab:olive"))
        ax.text(*(p - 0.05 * ey), name, fontsize=8, color="tab:green", ha="center")
    ax.annotate("", (0.33, 0.02), (0.33, 0.12), arrowprops=dict(arrowstyle="->", color="k"))
    ax.text(0.34, 0.06, "g", fontsize=12)
    ax.text(-0.02, 0.03, "O (shoulder)", fontsize=9, ha="right")
    ax.text(elbow[0] + 0.02, elbow[1] + 0.02, "O2 (elbow)", fontsize=9)
    ax.text(-0.30, 0.16, "x (dark green): along the segment, away from its joint\n"
            "y (olive): x turned +90°, in the motion plane\n"
            "accelerometers read specific force: hanging at rest, x = -g\n"
            "φ1 from the downward vertical (forward +), φ2 relative to segment 1",
            fontsize=8, va="top")
    ax.set_aspect("equal")
    ax.set_xlim(-0.32, 0.55)
    ax.set_ylim(-0.45, 0.2)
    ax.set_xlabel("forward [m]")
    ax.set_ylabel("up [m]")
    ax.set_title("limbkin: 2-link planar chain (paper Fig. 1), L = 0.30 m")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
