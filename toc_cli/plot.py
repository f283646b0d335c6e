"""``toc plot RESULT.h5``: PNG figures like the paper's (Agg backend).

states and controls against normalized time (Figs 5, 6, 9, 11, 12) with the
bounds drawn; the phase plane of two-state systems (Fig. 3); the controls at
the first, a middle and the last accepted iteration (Figs 3–4); the R history
(Fig. 7); tf and cumulative time against iteration (Fig. 2); the switching
functions with the switch times.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .errors import InputError


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _names(ds, default):
    names = ds.attrs.get("names")
    return [str(n) for n in names] if names is not None else default


def plot_result(path, out_dir=None) -> list[Path]:
    """Write the figures of one result file; return their paths."""
    path = Path(path)
    out_dir = Path(out_dir) if out_dir else path.with_suffix("")
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise InputError("", f"{path}: not a toc result file ({exc})") from None
    plt = _plt()
    files: list[Path] = []
    with h5:
        a = h5.attrs
        name = str(a.get("problem", path.stem))
        tf = float(a.get("tf", np.nan))
        bounds = np.asarray(a.get("bounds", np.zeros((0, 2))))

        def save(fig, stem):
            f = out_dir / f"{stem}.png"
            fig.tight_layout()
            fig.savefig(f, dpi=110)
            plt.close(fig)
            files.append(f)

        if "trajectory" in h5:
            g = h5["trajectory"]
            t = g["t"][()]
            eta = t / t[-1] if t[-1] > 0 else t
            X, U = g["states"][()], g["controls"][()]
            sn = _names(g["states"], [f"x{i + 1}" for i in range(X.shape[1])])
            cn = _names(g["controls"], [f"u{i + 1}" for i in range(U.shape[1])])
            fig, ax = plt.subplots(figsize=(7, 4))
            for i, s in enumerate(sn):
                ax.plot(eta, X[:, i], label=s)
            ax.set_xlabel("normalized time t/tf")
            ax.set_ylabel("states")
            ax.legend()
            ax.grid(alpha=0.3)
            ax.set_title(f"{name}: states, tf = {tf:.8g}")
            save(fig, "states")

            fig, axs = plt.subplots(len(cn), 1, figsize=(7, 2.2 * len(cn) + 0.8), squeeze=False)
            for i, c in enumerate(cn):
                ax = axs[i, 0]
                ax.step(eta, U[:, i], where="post", label=c)
                if i < len(bounds):
                    for b in bounds[i]:
                        ax.axhline(b, color="k", ls="--", lw=0.8)
                ax.set_ylabel(c)
                ax.grid(alpha=0.3)
            axs[-1, 0].set_xlabel("normalized time t/tf")
            axs[0, 0].set_title(f"{name}: controls (bounds dashed), tf = {tf:.8g}")
            save(fig, "controls")

            if X.shape[1] == 2:
                fig, ax = plt.subplots(figsize=(5.5, 5))
                ax.plot(X[:, 0], X[:, 1], label=f"final, tf = {tf:.6g}")
                if "loop" in h5 and "trajectory" in h5["loop"]:
                    L = h5["loop"]["trajectory"]["states"][()]
                    ax.plot(L[:, 0], L[:, 1], "--", label=f"loop, tf = {float(a.get('tf_loop', np.nan)):.6g}")
                if "warm_start" in h5:
                    W = h5["warm_start"]["states"][()]
                    ax.plot(W[:, 0], W[:, 1], ":", label="warm start (tf0)")
                ax.set_xlabel(sn[0])
                ax.set_ylabel(sn[1])
                ax.legend()
                ax.grid(alpha=0.3)
                ax.set_title(f"{name}: phase plane")
                save(fig, "phase_plane")

        if "snapshots" in h5:
            g = h5["snapshots"]
            stf, grid, ctl = g["tf"][()], g["t_norm"][()], g["controls"][()]
            picks = sorted({0, len(stf) // 2, len(stf) - 1})
            m = ctl.shape[1]
            fig, axs = plt.subplots(m, 1, figsize=(7, 2.2 * m + 0.8), squeeze=False)
            for j in range(m):
                for k, st in zip(picks, ("dotted", "dashed", "solid")):
                    axs[j, 0].plot(grid, ctl[k, j], ls=st, label=f"iteration {k}, tf = {stf[k]:.6g}")
                axs[j, 0].grid(alpha=0.3)
            axs[0, 0].legend(fontsize=8)
            axs[-1, 0].set_xlabel("normalized time t/tf")
            axs[0, 0].set_title(f"{name}: controls at the first, a middle and the last iteration")
            save(fig, "iterations_controls")

        if "iterations" in h5:
            it = h5["iterations"][()]
            if len(it):
                fig, ax = plt.subplots(figsize=(7, 4))
                k = np.arange(len(it))
                ok = it["success"]
                ax.plot(k[ok], it["tf"][ok], "o-", ms=3, label="accepted tf")
                ax.plot(k[~ok], it["tf"][~ok], "x", color="r", label="failed attempt")
                ax.set_xlabel("BVP attempt")
                ax.set_ylabel("tf")
                ax2 = ax.twinx()
                ax2.plot(k, np.cumsum(it["seconds"]), color="gray", lw=1, label="cumulative seconds")
                ax2.set_ylabel("cumulative seconds")
                ax.legend(loc="upper right")
                ax.grid(alpha=0.3)
                ax.set_title(f"{name}: convergence of the loop, tf = {tf:.8g}")
                save(fig, "convergence")

        if "R_history" in h5 and h5["R_history"].shape[1] > 1 and h5["R_history"].shape[0] > 1:
            Rh = h5["R_history"][()]
            fig, ax = plt.subplots(figsize=(7, 4))
            cn2 = [str(c) for c in a.get("controls", [])] or [f"u{i + 1}" for i in range(Rh.shape[1])]
            for j in range(Rh.shape[1]):
                ax.semilogy(Rh[:, j], "o-", ms=3, label=f"R for {cn2[j]}")
            ax.set_xlabel("accepted iteration")
            ax.set_ylabel("diagonal of R (eq. 23)")
            ax.legend()
            ax.grid(alpha=0.3)
            ax.set_title(f"{name}: energy weights, tf = {tf:.8g}")
            save(fig, "R_history")

        if "verification" in h5 and "sigma" in h5["verification"]:
            v = h5["verification"]
            ts, sig = v["t_sigma"][()], v["sigma"][()]
            cn3 = [str(c) for c in a.get("controls", [])]
            fig, ax = plt.subplots(figsize=(7, 4))
            for j in range(sig.shape[1]):
                scale = np.max(np.abs(sig[:, j])) or 1.0
                ax.plot(ts / ts[-1], sig[:, j] / scale, label=f"σ for {cn3[j] if j < len(cn3) else j}")
                if cn3 and cn3[j] in v["switch_times"]:
                    for s in v["switch_times"][cn3[j]][()]:
                        ax.axvline(s / ts[-1], color="k", lw=0.6, ls=":")
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xlabel("normalized time t/tf")
            ax.set_ylabel("switching function (scaled)")
            ax.legend()
            ax.grid(alpha=0.3)
            ax.set_title(f"{name}: switching functions and switch times, tf = {tf:.8g}")
            save(fig, "switching_functions")
    return files
