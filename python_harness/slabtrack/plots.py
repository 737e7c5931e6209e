"""Plots of track results (matplotlib, Agg canvas; no pyplot, no global backend change).

Each function takes result objects from :mod:`slabtrack.track` and an output path
(PNG, or any format matplotlib infers from the suffix) and returns the path written.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from .track import DecayRate, Dispersion, MovingLoadResult, PointReceptance

__all__ = ["plot_receptance", "plot_dispersion", "plot_decay", "plot_moving_load", "plot_cosim", "plot_noise"]

_DPI = 150

#: Waves attenuating faster than this (10 dB within 0.1 m) carry nothing measurable
#: along the track; the dispersion plot leaves them out.
MAX_PLOTTED_ATTENUATION_DB_PER_M = 100.0

_POSITION_LABELS = {"fastener": "above fastener", "midspan": "mid-span"}


def _figure(rows: int, height: float = 3.2) -> tuple:
    fig = Figure(figsize=(7.0, height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, squeeze=False)[:, 0]
    return fig, axes


def _save(fig: Figure, path) -> str:
    path = os.fspath(path)
    fig.savefig(path, dpi=_DPI)
    return path


def plot_receptance(result: PointReceptance, path) -> str:
    """Magnitude (log, m/N) and phase (deg) of the point receptances against frequency.

    Rail solid, slab dashed; one colour per position (e.g. above a fastener and at
    mid-span), all on the same axes.
    """
    fig, (ax_mag, ax_ph) = _figure(2)
    for j, (label, x) in enumerate(zip(result.labels, result.positions)):
        name = f"{_POSITION_LABELS.get(label, label)} (x = {x:.3f} m)"
        colour = f"C{j}"
        for values, part, style in ((result.rail[:, j], "rail", "-"),
                                    (result.slab[:, j], "slab", "--")):
            ax_mag.loglog(result.freqs, np.abs(values), style, color=colour,
                          label=f"{part}, {name}")
            ax_ph.semilogx(result.freqs, np.degrees(np.angle(values)), style, color=colour)
    ax_mag.set_ylabel("|receptance| (m/N)")
    ax_mag.set_title("Point receptance, unit force on the rail")
    ax_mag.legend(fontsize="small")
    ax_ph.set_ylabel("phase (deg)")
    ax_ph.set_ylim(-180.0, 180.0)
    ax_ph.set_yticks(np.arange(-180, 181, 90))
    ax_ph.set_xlabel("frequency (Hz)")
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def plot_dispersion(result: Dispersion, path, extended_zones: int = 0) -> str:
    """Dispersion curves: Re b (rad/m) and attenuation (dB/m, log) against frequency.

    Waves attenuating faster than :data:`MAX_PLOTTED_ATTENUATION_DB_PER_M` are left out.
    ``extended_zones`` > 0 also draws the images ``Re b + 2*pi*m/L``, 0 < |m| <=
    extended_zones (repeated-zone scheme), so the unfolded branches can be followed.
    """
    fig, (ax_re, ax_att) = _figure(2)
    f = np.broadcast_to(result.freqs[:, None], result.wavenumbers.shape)
    att = result.attenuation_db_per_m
    keep = np.isfinite(att) & (att <= MAX_PLOTTED_ATTENUATION_DB_PER_M)
    L = result.cell_length
    re = result.wavenumbers.real
    ax_re.plot(f[keep], re[keep], ".", ms=2, color="C0", label="first Brillouin zone")
    if extended_zones > 0 and np.isfinite(L):
        for m in range(-extended_zones, extended_zones + 1):
            if m != 0:
                ax_re.plot(f[keep], re[keep] + 2 * np.pi * m / L, ".", ms=1.5, color="C1",
                           alpha=0.5, label="images 2*pi*m/L" if m == 1 else None)
        ax_re.legend(fontsize="small")
    if np.isfinite(L):
        zone = np.pi / L * (2 * extended_zones + 1)
        ax_re.set_ylim(-zone, zone)
        for m in range(-extended_zones, extended_zones + 1):
            for edge in ((2 * m - 1) * np.pi / L, (2 * m + 1) * np.pi / L):
                ax_re.axhline(edge, color="0.6", lw=0.5)
    ax_re.set_ylabel("Re b (rad/m)")
    ax_re.set_title("Free waves of the periodic track")
    positive = keep & (att > 0)
    ax_att.semilogy(f[positive], att[positive], ".", ms=2, color="C0")
    ax_att.set_ylabel("attenuation (dB/m)")
    ax_att.set_xlabel("frequency (Hz)")
    for ax in (ax_re, ax_att):
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def _plain_log_label(value: float, _pos=None) -> str:
    """Tick label on a log axis: plain numbers, only at mantissas 1, 2, 3 and 5."""
    if not value > 0:
        return ""
    mantissa = value / 10.0 ** np.floor(np.log10(value))
    return f"{value:g}" if any(abs(mantissa - m) < 1e-6 for m in (1, 2, 3, 5)) else ""


def plot_decay(results: DecayRate | Sequence[DecayRate], path) -> str:
    """Decay rate per one-third-octave band (step plot, log y, dB/m), with the EN 15461
    validity limit (twice the measurement floor)."""
    if isinstance(results, DecayRate):
        results = [results]
    fig, (ax,) = _figure(1, height=3.8)
    first = results[0]
    n = len(first.bands)
    edges = np.arange(n + 1) - 0.5
    for j, res in enumerate(results):
        ax.stairs(res.rate, edges, baseline=None, color=f"C{j}", lw=1.5, label=f"{res.which} (x_ref = "
                  f"{res.x_ref:.3f} m)")
    if np.isfinite(first.floor):
        ax.axhline(2.0 * first.floor, color="k", ls=":", lw=1,
                   label=f"EN 15461 limit 2*DR_min = {2.0 * first.floor:.3f} dB/m")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(_plain_log_label))
    ax.yaxis.set_minor_formatter(FuncFormatter(_plain_log_label))
    ax.set_xticks(np.arange(n))
    ax.set_xticklabels([f"{b:g}" for b in first.bands], rotation=90)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("one-third-octave band centre (Hz)")
    ax.set_ylabel("decay rate (dB/m)")
    ax.set_title("Track decay rate (EN 15461)")
    ax.legend(fontsize="small")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    return _save(fig, path)


def plot_moving_load(result: MovingLoadResult, path) -> str:
    """|rail| and |slab| envelopes (m/N) along one cell with the fasteners marked, and the
    magnitudes of the rail harmonics A_n against order n (sideband frequency on top)."""
    fig, (ax_env, ax_h) = _figure(2)
    order = np.argsort(result.positions)
    x = result.positions[order]
    ax_env.plot(x, np.abs(result.rail[order]), "-", color="C0", label="rail at the load")
    ax_env.plot(x, np.abs(result.slab[order]), "--", color="C1", label="slab under the load")
    if result.fastener_positions is not None:
        for k, a in enumerate(result.fastener_positions):
            ax_env.axvline(a, color="0.5", lw=0.7, ls=":", label="fastener" if k == 0 else None)
    ax_env.set_yscale("log")
    ax_env.set_xlabel("load position in the cell (m)")
    ax_env.set_ylabel("|envelope| (m/N)")
    ax_env.set_title(f"Moving harmonic load: {result.freq:g} Hz at {result.speed:g} m/s")
    ax_env.legend(fontsize="small")

    mag = np.abs(result.harmonics)
    positive = mag[mag > 0]
    bottom = positive.min() / 3.0 if positive.size else 1e-30
    ax_h.vlines(result.orders, bottom, np.maximum(mag, bottom), color="C0", lw=1)
    ax_h.plot(result.orders, np.maximum(mag, bottom), "o", ms=3, color="C0")
    ax_h.set_yscale("log")
    ax_h.set_ylim(bottom=bottom)
    ax_h.set_xlabel("harmonic order n")
    ax_h.set_ylabel("|A_n| (m/N)")
    L = result.cell_length
    if result.speed > 0 and np.isfinite(L):
        step = result.speed / L
        top = ax_h.secondary_xaxis(
            "top", functions=(lambda n: result.freq + n * step, lambda f: (f - result.freq) / step))
        top.set_xlabel("sideband frequency f + n v/L (Hz)")
    for ax in (ax_env, ax_h):
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


#: Welch segments of the co-simulation spectra: about this long [s] (Hann window, 50 % overlap),
#: i.e. a 10 Hz resolution, fine enough to separate the 128 Hz fastener-passing lines at 300 km/h.
COSIM_WELCH_SEGMENT_S = 0.1


def _cosim_contacts(table) -> list:
    """Suffixes of the contacts to plot: all for up to 4, else the first wheel of each rail pair."""
    names = [c for c in table.columns if c.startswith("contact_force")]
    suffixes = [c[len("contact_force"):] for c in names]
    return suffixes if len(suffixes) <= 4 else suffixes[::2][:4]


#: Length of track shown in the zoom of the co-simulation signals [m]: two default cells.
COSIM_ZOOM_M = 13.0


def plot_cosim(table, out) -> list:
    """The co-simulation plots: the contact force of the first contact over the whole run, and
    contact force and rail displacement against position over the last ``COSIM_ZOOM_M`` of track
    that every plotted contact has run over (``cosim_signals.png``); their spectra, Welch power
    spectral densities (``cosim_spectra.png``). Returns the paths."""
    from scipy.signal import welch

    out = os.fspath(out)
    contacts = _cosim_contacts(table)
    speed = table.attrs.get("speed_m_per_s")
    status = "" if table.attrs.get("complete", True) else "  [INCOMPLETE RUN]"
    fig, (ax_all, ax_f, ax_u) = _figure(3, height=2.6)
    s0 = contacts[0]
    ax_all.plot(table[f"position{s0}"].to_numpy(), table[f"contact_force{s0}"].to_numpy() / 1e3, lw=0.4,
                color="C0")
    ax_all.set_ylabel("contact force (kN)")
    ax_all.set_xlabel(f"position of contact {s0[1:] or 0} (m)")
    ax_all.set_title(f"co-simulation, {speed * 3.6:.0f} km/h{status}" if speed else f"co-simulation{status}")
    hi = min(table[f"position{s}"].iloc[-1] for s in contacts)
    lo = max(max(table[f"position{s}"].iloc[0] for s in contacts), hi - COSIM_ZOOM_M)
    styles = ("-", "--", ":", "-.")
    for j, s in enumerate(contacts):
        label = f"contact {s[1:]}" if s else "contact"
        x = table[f"position{s}"].to_numpy()
        sel = (x >= lo) & (x <= hi)
        ax_f.plot(x[sel], table[f"contact_force{s}"].to_numpy()[sel] / 1e3, lw=0.8, ls=styles[j % 4], label=label)
        ax_u.plot(x[sel], table[f"rail_displacement{s}"].to_numpy()[sel] * 1e3, lw=0.8, ls=styles[j % 4],
                  label=label)
    ax_f.set_ylabel("contact force (kN)")
    ax_u.set_ylabel("rail displ. (mm, down)")
    ax_u.set_xlabel("position along the track (m): every contact over the same stretch")
    for ax in (ax_all, ax_f, ax_u):
        ax.grid(True, alpha=0.3)
    for ax in (ax_f, ax_u):
        ax.legend(fontsize=7, ncols=min(len(contacts), 4))
    signals = _save(fig, os.path.join(out, "cosim_signals.png"))

    t = table["time"].to_numpy()
    files = [signals]
    if t.size >= 16:
        fs = 1.0 / (t[1] - t[0])
        nper = int(min(t.size, max(16, round(COSIM_WELCH_SEGMENT_S * fs))))
        fig, (ax_f, ax_u) = _figure(2)
        for s in contacts:
            label = f"contact {s[1:]}" if s else "contact"
            for ax, col in ((ax_f, "contact_force"), (ax_u, "rail_displacement")):
                y = table[f"{col}{s}"].to_numpy()
                f, p = welch(y - y.mean(), fs=fs, window="hann", nperseg=nper, noverlap=nper // 2)
                ax.loglog(f[1:], p[1:], lw=0.8, label=label)
        ax_f.set_ylabel("contact force PSD (N²/Hz)")
        ax_u.set_ylabel("rail displacement PSD (m²/Hz)")
        ax_u.set_xlabel("frequency (Hz)")
        ax_f.set_title(f"Welch PSD: Hann window, {nper} samples ({nper / fs:.3g} s), 50 % overlap{status}")
        track = table.attrs.get("track") or {}
        spacing = (track.get("fastener") or {}).get("spacing")
        for ax in (ax_f, ax_u):
            ax.grid(True, which="both", alpha=0.3)
            if speed and spacing:
                ax.axvline(speed / spacing, color="k", lw=0.6, ls=":", label="fastener passing")
            ax.legend(fontsize=7)
        files.append(_save(fig, os.path.join(out, "cosim_spectra.png")))
    return files


def plot_noise(result: dict, out) -> list:
    """The noise plots: sound power per one-third octave of rail, slab and total
    (``noise_power.png``), the directivity of rail and slab at kx = 0 (``noise_directivity.png``),
    and the pass-by A-weighted level at the ISO 3095 positions (``noise_passby.png``)."""
    out = os.fspath(out)
    bands = result["bands"]
    files = []
    fig, (ax,) = _figure(1, height=3.6)
    x = np.arange(len(bands))
    for k, style in (("rail", "o-"), ("slab", "s-"), ("total", "k-")):
        ax.plot(x, result["Lw_dB"][k], style, ms=3, lw=1.2 if k == "total" else 0.9,
                label=f"{k} ({result['LwA_dB'][k]:.1f} dB(A))")
    ax.set_xticks(x[::2], [f"{b:g}" for b in bands.nominal[::2]], rotation=45, fontsize=7)
    ax.set_xlabel("one-third octave band (Hz)")
    ax.set_ylabel("sound power level (dB re 1 pW)")
    ax.set_title(f"radiated sound power, {result['speed_m_per_s'] * 3.6:.0f} km/h")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    files.append(_save(fig, os.path.join(out, "noise_power.png")))

    fig = Figure(figsize=(7.0, 3.4), layout="constrained")
    FigureCanvasAgg(fig)
    for j, name in enumerate(("rail", "slab")):
        tab = result["tables"][name]
        axp = fig.add_subplot(1, 2, j + 1, projection="polar")
        for i, f in enumerate(tab.directivity_freqs):
            axp.plot(tab.angles, 10 * np.log10(np.maximum(tab.directivity[i], 1e-6)), lw=1, label=f"{f:g} Hz")
        axp.set_thetamin(0)
        axp.set_thetamax(180)
        axp.set_rlim(-30, 10)
        axp.set_rticks([-20, -10, 0, 10])
        axp.tick_params(axis="y", labelsize=6)
        axp.set_title(f"{name}: |p|² / mean (dB), kx = 0", fontsize=9)
        axp.legend(fontsize=6, loc="lower center")
    files.append(_save(fig, os.path.join(out, "noise_directivity.png")))

    fig, (ax,) = _figure(1, height=3.2)
    for pos, pb in result["passby"].items():
        ax.plot(pb["t"], pb["LpA"], lw=1, label=f"{pos} / {pb['height_m']:g} m: L_pAeq,Tp {pb['LpAeq_Tp']:.1f}, "
                                                f"TEL {pb['TEL']:.1f} dB(A)")
        Tp = pb["T_p"]
    ax.axvspan(0, Tp, color="0.9", label="T_p")
    ax.set_xlim(-2 * Tp, 3 * Tp)
    ax.set_xlabel("time after the front passes (s)")
    ax.set_ylabel("L_pA (dB re 20 µPa)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    files.append(_save(fig, os.path.join(out, "noise_passby.png")))
    return files


def plot_sweep_output(table, output: str, params: Sequence[str], path, unit: str = "",
                      param_units: dict | None = None) -> str:
    """One scalar output of a parameter study (:mod:`slabtrack.sweep`) against each varied
    parameter, one panel per parameter: every finished case as a dot, the main-effect means
    (the output averaged over the other parameters at each level) as a line. Log axes where the
    values are positive and span more than a decade."""
    ok = table[table["status"] == "ok"]
    param_units = param_units or {}
    fig, axes = _figure(len(params), height=2.6)
    y_all = ok[output].to_numpy(dtype=float)
    for ax, p in zip(axes, params):
        x = ok[p].to_numpy(dtype=float)
        ax.plot(x, y_all, "o", ms=3, color="0.6", label="cases")
        levels = np.unique(x[np.isfinite(x)])
        means = [np.nanmean(y_all[x == v]) for v in levels]
        ax.plot(levels, means, "-", color="C0", lw=1.5, marker="s", ms=4, label="mean over the other parameters")
        if levels.size and levels.min() > 0 and levels.max() / levels.min() > 10:
            ax.set_xscale("log")
        finite = y_all[np.isfinite(y_all)]
        if finite.size and finite.min() > 0 and finite.max() / finite.min() > 10:
            ax.set_yscale("log")
        pu = param_units.get(p)
        ax.set_xlabel(f"{p} ({pu})" if pu and pu != "-" else p)
        ax.set_ylabel(f"({unit})" if unit else "")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_title(output, fontsize=9)
    axes[0].legend(fontsize=7)
    failed = int((table["status"] != "ok").sum())
    if failed:
        axes[-1].annotate(f"{failed} case(s) not finished or failed: not shown", (0.01, 0.02),
                          xycoords="axes fraction", fontsize=7, color="C3")
    return _save(fig, path)


def plot_sweep_sensitivity(sens, path) -> str:
    """The sensitivity ranking of a parameter study (:func:`slabtrack.sweep.sensitivity`): per
    output (rows) the importance of each parameter (columns, the share of the output's main-effect
    swing, 0..1, colour), annotated with its rank and the elasticity d ln(out)/d ln(param)."""
    outputs = list(dict.fromkeys(sens["output"]))
    params = list(dict.fromkeys(sens["parameter"]))
    imp = np.full((len(outputs), len(params)), np.nan)
    for r in sens.itertuples():
        imp[outputs.index(r.output), params.index(r.parameter)] = r.importance
    fig = Figure(figsize=(2.2 + 1.6 * len(params), 1.2 + 0.32 * len(outputs)), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    im = ax.imshow(imp, cmap="viridis", vmin=0.0, vmax=1.0, aspect="auto")
    for r in sens.itertuples():
        i, j = outputs.index(r.output), params.index(r.parameter)
        e = "e = n/a" if not np.isfinite(r.elasticity) else f"e = {r.elasticity:+.2f}"
        ax.text(j, i, f"#{int(r.rank)}  {e}", ha="center", va="center", fontsize=6,
                color="w" if r.importance < 0.6 else "k")
    ax.set_xticks(range(len(params)), params, rotation=20, fontsize=7)
    ax.set_yticks(range(len(outputs)), outputs, fontsize=6)
    ax.set_title("sensitivity: share of each output's main-effect swing (rank, elasticity)", fontsize=8)
    fig.colorbar(im, ax=ax, label="importance", shrink=0.8)
    return _save(fig, path)
