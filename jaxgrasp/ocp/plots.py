"""Figures of a plan in the paper's style (Figs. 8-12), from a fine-grid :class:`Verification`."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxgrasp.model import path as _path# noqa: E402


def plot_plan(scn, ver, title: str, out: str | Path) -> Path:
    """Velocity twist (Figs. 8-9), friction conditions per pad (Figs. 10-11) and joint-speed
    ratios of both arms (Fig. 12) for one plan; saved as PNG (or any matplotlib format)."""
    g = ver.samples
    t = g["t"]
    mo = _path.object_motion(scn, np.clip(g["s"], 0, 1), g["s_dot"], g["s_ddot"])
    r_dot, omega = np.asarray(mo.r_dot), np.asarray(mo.omega)
    fig, ax = plt.subplots(3, 2, figsize=(12, 10), constrained_layout=True)
    a = ax[0, 0]
    for i, c in enumerate("xyz"):
        a.plot(t, r_dot[:, i], label=f"$\\dot r_{c}$")
    a.plot(t, np.linalg.norm(r_dot, axis=-1), "k--", label=r"$\|\dot r\|$")
    a.set(xlabel="t [s]", ylabel="m/s", title="object linear velocity")
    a.legend(fontsize=8, loc="upper right")
    a = ax[0, 1]
    for i, c in enumerate("xyz"):
        a.plot(t, omega[:, i], label=f"$\\omega_{c}$")
    a.plot(t, np.linalg.norm(omega, axis=-1), "k--", label=r"$\|\omega\|$")
    a.set(xlabel="t [s]", ylabel="rad/s", title="object angular velocity")
    a.legend(fontsize=8, loc="upper right")
    for j, side in enumerate(("left", "right")):
        a = ax[1, j]
        a.plot(t, g[f"f_N_{side}"], "b", label=r"$|f_N|$")
        a.plot(t, g[f"f_T_over_mu_{side}"], color="purple", label=r"$f_T/\mu^*$")
        a.plot(t, g[f"t_N_over_c_{side}"], "g", label=r"$|t_N|/(\frac{2}{3}\mu^* R)$")
        a.plot(t, g["f_p"], "k--", label=r"$f_p$")
        a.set(xlabel="t [s]", ylabel="N", title=f"{side} pad: friction conditions")
        a.legend(fontsize=8, loc="upper right")
    qmax = np.concatenate([np.asarray(scn.qdot_max)] * 2)
    ratio = g["q_dot"] / qmax
    for j, side in enumerate(("left", "right")):
        a = ax[2, j]
        for i in range(6):
            a.plot(t, ratio[:, 6 * j + i], label=f"joint {i + 1}")
        a.axhline(1.0, color="k", lw=0.8)
        a.axhline(-1.0, color="k", lw=0.8)
        a.set(xlabel="t [s]", ylabel=r"$\dot q / \dot q_{max}$", title=f"{side} arm joint-speed ratios")
        a.legend(fontsize=7, ncol=3, loc="upper right")
    fig.suptitle(title)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
