"""Plots of the validation tests (product and reference on the same axes), written to
docs/validation/ as PNG with the Agg backend.

Plotting is a side effect only: every public function here catches its own errors and
turns them into a warning, so a plot can neither make a test pass nor make it fail.
The tests call these functions *before* their assertions, so a failing check still
leaves its plot behind for inspection.
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import numpy as np

#: Where the validation plots go (docs/validation/ of the repository).
PLOT_DIR = Path(__file__).resolve().parents[2] / "docs" / "validation"

_COLOURS = ("C0", "C1", "C2", "C3", "C4", "C5")


def _guarded(fn):
    """Run a plotting function; any exception becomes a warning (plots never decide a test)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            import matplotlib

            matplotlib.use("Agg", force=True)
            import matplotlib.pyplot as plt

            try:
                return fn(plt, *args, **kwargs)
            finally:
                plt.close("all")
        except Exception as exc:  # noqa: BLE001 - deliberately broad: plots must not fail tests
            warnings.warn(f"validation plot {fn.__name__} not written: {exc!r}", stacklevel=2)
            return None

    return wrapper


def _save(fig, name: str) -> Path:
    PLOT_DIR.mkdir(parents=True, exist_ok=True)
    path = PLOT_DIR / name
    fig.savefig(path, dpi=110)
    return path


@_guarded
def receptance_plot(plt, name, title, freqs, curves, tol=None, excluded=None):
    """Magnitude (log-log), phase and relative difference of receptances.

    ``curves``: list of (label, product (n_freq,), reference (n_freq,)) complex arrays, m/N.
    ``tol``: relative tolerance drawn on the difference panel; ``excluded``: optional list
    of boolean masks (one per curve) of frequencies left out of the check (drawn as rings).
    """
    freqs = np.asarray(freqs, dtype=float)
    fig, ax = plt.subplots(3, 1, figsize=(8.0, 9.5), sharex=True,
                           gridspec_kw={"height_ratios": [2.2, 1.4, 1.2]})
    for i, (label, prod, ref) in enumerate(curves):
        c = _COLOURS[i % len(_COLOURS)]
        prod, ref = np.asarray(prod), np.asarray(ref)
        ax[0].loglog(freqs, np.abs(prod), "-", color=c, lw=1.4, label=f"{label}: slabtrack")
        ax[0].loglog(freqs, np.abs(ref), "o", color=c, ms=3.2, mfc="none", label=f"{label}: FE")
        ax[1].semilogx(freqs, np.degrees(np.angle(prod)), "-", color=c, lw=1.4)
        ax[1].semilogx(freqs, np.degrees(np.angle(ref)), "o", color=c, ms=3.2, mfc="none")
        err = np.abs(prod / ref - 1.0)
        ax[2].loglog(freqs, np.maximum(err, 1e-16), "-", color=c, lw=1.0)
        if excluded is not None and np.any(excluded[i]):
            ax[2].loglog(freqs[excluded[i]], np.maximum(err[excluded[i]], 1e-16), "s",
                         color=c, ms=6, mfc="none", label="excluded")
    if tol is not None:
        ax[2].axhline(tol, color="k", ls="--", lw=1.0, label=f"tolerance {tol:g}")
        ax[2].legend(fontsize=8, loc="upper left")
    ax[0].set_ylabel("|receptance| (m/N)")
    ax[1].set_ylabel("phase (deg)")
    ax[1].set_ylim(-185, 185)
    ax[1].set_yticks([-180, -90, 0, 90, 180])
    ax[2].set_ylabel("|H/H_FE - 1|")
    ax[2].set_xlabel("frequency (Hz)")
    ax[0].set_title(title, fontsize=10)
    ax[0].legend(fontsize=7, ncol=2)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return _save(fig, name)


@_guarded
def moving_load_plot(plt, name, title, pos_fine, rail_fine, slab_fine, pos_ref, rail_ref,
                     slab_ref, cell_length, fasteners, slab_length=None):
    """Moving-load envelopes |u| and phase against load position within one cell: the product
    on a fine grid (lines), the time-stepped FE at its positions (markers)."""
    fig, ax = plt.subplots(2, 2, figsize=(11.0, 7.0), sharex=True)
    for col, (what, fine, ref) in enumerate((("rail at the load", rail_fine, rail_ref),
                                             ("slab under the load", slab_fine, slab_ref))):
        ax[0, col].plot(pos_fine, np.abs(fine), "-", color="C0", lw=1.4, label="slabtrack")
        ax[0, col].plot(pos_ref, np.abs(ref), "o", color="C1", ms=4, mfc="none",
                        label="FE time-stepped")
        ax[1, col].plot(pos_fine, np.degrees(np.angle(fine)), "-", color="C0", lw=1.4)
        ax[1, col].plot(pos_ref, np.degrees(np.angle(ref)), "o", color="C1", ms=4, mfc="none")
        ax[0, col].set_title(what, fontsize=10)
        ax[0, col].set_ylabel("|envelope| (m/N)")
        ax[1, col].set_ylabel("phase (deg)")
        ax[1, col].set_xlabel("load position in the cell (m)")
        for a in ax[:, col]:
            for xf in fasteners:
                a.axvline(xf, color="0.8", lw=0.8, zorder=0)
            if slab_length is not None:
                a.axvspan(slab_length, cell_length, color="0.9", zorder=0)
            a.grid(True, alpha=0.3)
        ax[0, col].legend(fontsize=8)
    fig.suptitle(title + "  (grey lines: fasteners; shaded: joint gap)", fontsize=10)
    fig.tight_layout()
    return _save(fig, name)


@_guarded
def decay_plot(plt, name, title, bands, product, reference, disp_freqs=None, disp_att=None,
               floor=None, extra=None):
    """EN 15461 decay rate per band: product and FE, plus the least Bloch-wave attenuation
    -8.686 Im q (dB/m) from the product's dispersion relation. ``extra``: optional list of
    (label, bands, product, reference) drawn the same way (e.g. the slab decay)."""
    fig, ax = plt.subplots(figsize=(8.0, 5.2))
    ax.loglog(bands, product, "s-", color="C0", ms=5, label="rail: slabtrack decay_rate")
    ax.loglog(bands, reference, "o", color="C1", ms=8, mfc="none",
              label="rail: FE receptances + EN 15461 formula")
    for i, (label, b, p, r) in enumerate(extra or ()):
        ax.loglog(b, p, "^-", color=f"C{i + 3}", ms=5, label=f"{label}: slabtrack")
        ax.loglog(b, r, "D", color=f"C{i + 3}", ms=8, mfc="none", label=f"{label}: FE")
    if disp_freqs is not None:
        ax.loglog(disp_freqs, disp_att, "-", color="C2", lw=1.2,
                  label="least Bloch-wave attenuation -8.686 Im q")
    if floor is not None:
        ax.axhline(2 * floor, color="k", ls=":", lw=1.0, label="2 x EN 15461 floor")
    ax.set_xlabel("one-third-octave band / frequency (Hz)")
    ax.set_ylabel("decay rate (dB/m)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, name)


@_guarded
def moving_convergence(plt, B, curves, path="moving_load_convergence.png"):
    """Error of the moving-load envelope (v = 0, against the stationary receptance) against the
    wavenumber cut-off B, with and without the last-octave tail correction. ``curves``:
    {label: errors}."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for i, (label, err) in enumerate(curves.items()):
        ax.loglog(B, err, "s--" if "without" in label else "o-", color=_COLOURS[i % len(_COLOURS)], label=label)
    ax.loglog(B, 0.5 * curves[next(iter(curves))][0] * B[0] / B, ":", color="grey", label="slope 1/B")
    ax.set_xlabel("wavenumber cut-off B (rad/m)")
    ax.set_ylabel("relative error of the rail envelope")
    ax.set_title("Moving-load integral: convergence in the cut-off (v = 0 vs stationary)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(PLOT_DIR / path, dpi=110)
