"""Figures of one rollout: the paper's Figs. 14-19 with slip and tracking error."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxgrasp.sim.config import RolloutConfig
from jaxgrasp.sim.metrics import local_forces, slip_series
from jaxgrasp.sim.records import RolloutResult


def plot_rollout(res: RolloutResult, out: str | Path) -> Path:
    """Figs. 14-15 (|f_N| vs |f_T|/mu per pad) and 16-19 (sum of pad forces in F_l, sensed
    vs model) of the paper for one rollout, plus slip and tracking error; saved to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scn, ref, rec = res.scn, res.ref, res.rec
    t = np.asarray(ref.t)
    f_loc, _ = local_forces(scn, rec)
    f_loc, f_mod = np.asarray(f_loc), np.asarray(ref.f_model)
    k0 = int(round((RolloutConfig().t_release + RolloutConfig().t_squeeze) / RolloutConfig().dt))
    tang, rot = (np.asarray(a) for a in slip_series(scn, rec, k0))
    sel = t >= -0.5
    mu = res.mu_true
    fig, ax = plt.subplots(3, 3, figsize=(15, 11))
    for j, name in enumerate(("left", "right")):
        a = ax[0, j]
        fT = np.hypot(f_loc[:, j, 0], f_loc[:, j, 1])
        a.plot(t[sel], np.abs(f_loc[sel, j, 2]), "b", label=r"$|\hat f_{%s,N}|$ sim" % name[0])
        a.plot(t[sel], fT[sel] / mu, color="purple",
               label=r"$|\hat f_{%s,T}|/\mu_{true}$ sim" % name[0])
        a.plot(t[sel], np.abs(f_mod[sel, j, 2]), "k--", label="model $|f_N|$")
        a.plot(t[sel], np.hypot(f_mod[sel, j, 0], f_mod[sel, j, 1]) / mu, "k:",
               label=r"model $|f_T|/\mu_{true}$")
        a.set_title(f"{name} pad: friction cone (Figs. 14-15)")
        a.set_xlabel("t [s]")
        a.set_ylabel("N")
        a.legend(fontsize=7)
    a = ax[0, 2]
    a.plot(t[sel], 1e3 * tang[sel, 0], label="left tangential slip [mm]")
    a.plot(t[sel], 1e3 * tang[sel, 1], label="right tangential slip [mm]")
    a.plot(t[sel], np.degrees(rot[sel, 0]), "--", label="left rotation [deg]")
    a.plot(t[sel], np.degrees(rot[sel, 1]), "--", label="right rotation [deg]")
    a.set_title(f"slip relative to the pads (mu_true = {mu:.3g})")
    a.set_xlabel("t [s]")
    a.legend(fontsize=7)
    labels = [r"$f_{l,Tx}+f_{r,Tx}$", r"$f_{l,Ty}+f_{r,Ty}$", r"$f_{l,N}+f_{r,N}$"]
    for i in range(3):
        a = ax[1, i]
        a.plot(t[sel], f_loc[sel, 0, i] + f_loc[sel, 1, i], label="sim (sensed)")
        a.plot(t[sel], f_mod[sel, 0, i] + f_mod[sel, 1, i], "k--", label="model")
        a.set_title(labels[i] + " in $F_l$ (Figs. 16-19)")
        a.set_xlabel("t [s]")
        a.set_ylabel("N")
        a.legend(fontsize=7)
    c = np.asarray(rec.box_pos)
    err = np.linalg.norm(c - np.asarray(ref.box_c), axis=-1)
    a = ax[2, 0]
    a.plot(t[sel], 1e3 * err[sel])
    a.set_title("box tracking error [mm]")
    a.set_xlabel("t [s]")
    a = ax[2, 1]
    for j, name in enumerate(("left", "right")):
        a.plot(t[sel], f_loc[sel, j, 2], label=f"{name} $f_N$ sim")
        a.plot(t[sel], f_mod[sel, j, 2], "--", label=f"{name} $f_N$ model")
    a.set_title("normal forces (signed, $F_l$)")
    a.legend(fontsize=7)
    a = ax[2, 2]
    a.plot(t, np.asarray(ref.f_p), "k--", label="desired $f_p$")
    dhp = np.asarray(rec.dh_p)
    a.plot(t, np.asarray(ref.f_p) - np.einsum("ni,ni->n", dhp[:, :3], np.asarray(ref.ctrl.z_l)),
           label="sensed $f_p = V^\\dagger h$ (z_l)")
    a.set_title("internal force (whole rollout, squeeze-up included)")
    a.legend(fontsize=7)
    m = res.metrics
    fig.suptitle(f"{scn.name}: rollout ({res.backend}), slip {m['slip_max_mm']:.3g} mm, "
                 f"track {m['track_err_max_mm']:.3g} mm, eps_l max/med {m['eps_l_max']:.1f}/"
                 f"{m['eps_l_med']:.1f} %, eps_r {m['eps_r_max']:.1f}/{m['eps_r_med']:.1f} %")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out

__all__ = ["plot_rollout"]
