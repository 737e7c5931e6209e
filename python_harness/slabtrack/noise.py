"""Radiated noise from a co-simulation: contact forces -> track vibration -> 2.5D BEM -> levels.

``slabtrack noise RESULTS --out DIR`` (and :func:`noise_from_results`). The chain (docs/noise.md):

1. **Contact-force spectra.** Per wheel, the one-sided PSD ``S_F(f)`` [N^2/Hz] of the logged
   contact force (mean removed), by Welch's method: Hann window, segments of ``WELCH_SEGMENT_S``
   (or the whole record when shorter), 50 % overlap, averaged.
2. **Track vibration per unit force.** For a unit harmonic load ``exp(i 2 pi f t)`` moving at the
   speed, the core's :meth:`Track.moving_spectrum` gives the fixed-frame rail and slab fields as
   components ``(b_j, n)`` with amplitude ``R_jn`` (m/N), wavenumber
   ``kappa_jn = b_j + 2 pi n / L`` and frequency ``omega_j = 2 pi f - b_j v`` (Doppler).
3. **Radiation.** Each component radiates as a 2.5D problem at ``|omega_j|`` and ``kx = kappa_jn``.
   For a cross-section in rigid vertical motion, ``P(omega, kx) = (k / k_e) P_2D(k_e)`` with
   ``k_e = sqrt(k^2 - kx^2)`` (the 2.5D problem is the 2D one at ``k_e`` with the boundary data
   scaled by ``k/k_e``), and 0 for ``|kx| >= k``. ``P_2D(k_e)`` -- W/m per (m/s)^2 of vertical
   velocity amplitude -- is tabulated once per section over ``k_e`` with the BEM
   (:mod:`slabtrack.bem`), so the wavenumber integral costs an interpolation (with an impedance
   ground beside the slab, ``ground_flow_resistivity``, times a BEM ratio table over frequency and
   ``k_e / k``: the admittance acts with ``k``, docs/noise.md section 2b). The time-averaged
   power of the unit load is then (Parseval in x, different frequencies incoherent)
   ``W1(f) = (1/2 pi) sum_j w_j sum_n omega_j^2 |R_jn|^2 P(omega_j, kappa_jn)`` [W per N^2 of
   complex force amplitude], counted in the band of the radiated frequency ``|omega_j| / 2 pi``.
4. **Bands and levels.** A random force of PSD ``S_F`` has mean square ``S_F df`` in ``df``, i.e.
   complex amplitude ``|F|^2 = 2 S_F df``: band power ``W_b = sum_f 2 S_F(f) df W1_b(f)``. Sound
   power levels re 1 pW per one-third octave (50-5000 Hz), A-weighted totals.
5. **Pass-by.** Per wheelset, rail and slab radiate as moving sources spread along the track by
   the decay rates of rail and slab; the ISO 3095 positions (7.5 m / 1.2 m, 25 m / 3.5 m) get the
   pass-by time history, ``L_pAeq,Tp`` and TEL (:mod:`slabtrack.acoustics`).

Also written per unit force (``W1``, i.e. W per N^2) and per unit roughness (the contact-force
spectrum divided by the roughness spectrum of the log), so a user can rescale without re-running.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import ParameterError

__all__ = ["WELCH_SEGMENT_S", "force_psd", "RadiationTable", "unit_force_power", "noise_from_results"]

#: Welch segment length [s]: 10 Hz resolution, so that every one-third octave from 50 Hz up holds
#: at least one frequency line; about 19 segments (with 50 % overlap) in the default 1 s run.
WELCH_SEGMENT_S = 0.1
#: Sound power reference [W] and pressure reference [Pa].
W_REF, P_REF = 1e-12, 2e-5
#: The two rails radiate as identical, incoherent copies of one (docs/noise.md).
RAILS = 2
#: Frequencies of the unit-load solutions per one-third octave (the band's geometric points).
POINTS_PER_BAND = 3
BAND_RANGE_HZ = (50.0, 5000.0)
#: With an impedance ground beside the slab (``ground_flow_resistivity``): the nodes in
#: ``nu = k_e / k`` of the ratio table ``P_impedance / P_rigid`` (docs/noise.md section 2b); outside
#: them (k_e < 0.02 k) the ratio is held.
GROUND_RATIO_NU = (0.02, 0.05, 0.12, 0.25, 0.45, 0.7, 1.0)


def force_psd(time, force, segment: float = WELCH_SEGMENT_S):
    """One-sided PSD of a force record: ``(f [Hz], S_F [N^2/Hz])``, Welch, Hann, 50 % overlap.

    The mean (the static load) is removed: it radiates nothing. ``sum S_F df`` equals the variance
    of the record (Parseval, to the window's leakage).
    """
    from scipy.signal import welch

    t = np.asarray(time, dtype=float)
    y = np.asarray(force, dtype=float)
    if t.size < 16 or not np.all(np.isfinite(y)):
        raise ParameterError("contact_force", "a finite record of at least 16 samples", f"{t.size} samples")
    dt = float(np.median(np.diff(t)))
    nper = int(min(t.size, max(16, round(segment / dt))))
    f, S = welch(y - y.mean(), fs=1.0 / dt, window="hann", nperseg=nper, noverlap=nper // 2,
                 scaling="density", detrend=False)
    return f, S


@dataclass
class RadiationTable:
    """``P_2D(k_e)`` of a cross-section in rigid vertical motion [W/m per (m/s)^2 velocity
    amplitude], tabulated on ``ke`` [rad/m] (with P_2D(0) = 0), interpolated linearly in between.
    ``directivity``: far-field ``|p|^2`` pattern at kx = 0 on the angles ``angles`` (rad, from the
    horizontal, 0..pi) at ``directivity_freqs`` (Hz).

    ``ground``: the ground plane beside the section (``"rigid"``, or the ``repr`` of a
    :class:`slabtrack.bem.ImpedanceGround`). With an impedance ground, ``P_2D`` is still the rigid
    ground's and ``ratio`` (``ratio_freqs`` Hz x ``ratio_nu`` = ``k_e / k``) holds ``P_impedance /
    P_rigid`` of the 2.5D problem, interpolated linearly in ``(ln f, ln nu)`` and held outside the
    grid: the admittance acts with ``k beta`` (``k = w / c``), so the 2.5D power is no longer a
    function of ``k_e`` alone (docs/noise.md section 2b)."""

    name: str
    ke: np.ndarray
    power: np.ndarray
    c: float = 343.0
    rho: float = 1.21
    directivity_freqs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    angles: np.ndarray = field(default_factory=lambda: np.zeros(0))
    directivity: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    ground: str = "rigid"
    ratio_freqs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ratio_nu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ratio: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def ground_ratio(self, freq, nu) -> np.ndarray:
        """``P_impedance / P_rigid`` at the frequencies ``freq`` (Hz) and ``nu = k_e / k`` (arrays
        broadcast); 1 for a rigid ground."""
        freq, nu = np.broadcast_arrays(np.asarray(freq, dtype=float), np.asarray(nu, dtype=float))
        if self.ratio.size == 0:
            return np.ones(freq.shape)
        lf, ln = np.log(self.ratio_freqs), np.log(self.ratio_nu)
        x = np.clip(np.log(np.maximum(freq, 1e-300)), lf[0], lf[-1])
        y = np.clip(np.log(np.maximum(nu, 1e-300)), ln[0], ln[-1])
        i = np.clip(np.searchsorted(lf, x) - 1, 0, max(len(lf) - 2, 0))
        j = np.clip(np.searchsorted(ln, y) - 1, 0, max(len(ln) - 2, 0))
        fx = (x - lf[i]) / (lf[i + 1] - lf[i]) if len(lf) > 1 else np.zeros_like(x)
        fy = (y - ln[j]) / (ln[j + 1] - ln[j]) if len(ln) > 1 else np.zeros_like(y)
        R = self.ratio
        i1, j1 = np.minimum(i + 1, len(lf) - 1), np.minimum(j + 1, len(ln) - 1)
        return ((1 - fx) * ((1 - fy) * R[i, j] + fy * R[i, j1]) + fx * ((1 - fy) * R[i1, j] + fy * R[i1, j1]))

    def power_25d(self, omega, kx) -> np.ndarray:
        """``P(omega, kx) = (k/k_e) P_2D(k_e)`` for ``|kx| < k``, else 0 (arrays broadcast)."""
        k = np.abs(np.asarray(omega, dtype=float)) / self.c
        kx = np.asarray(kx, dtype=float)
        ke2 = k * k - kx * kx
        out = np.zeros(np.broadcast(k, kx).shape)
        rad = ke2 > 0
        ke = np.sqrt(np.where(rad, ke2, 0.0))
        p2d = np.interp(ke, self.ke, self.power, right=np.nan)
        if np.any(rad & ~np.isfinite(p2d)):
            raise ParameterError("radiation", f"a table up to k_e = {ke[rad].max():.4g} rad/m",
                                 f"one up to {self.ke[-1]:.4g} rad/m")
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(rad, np.broadcast_to(k, out.shape) / np.where(rad, ke, 1.0), 0.0)
        out[rad] = (ratio * p2d)[rad]
        if self.ratio.size:                                  # impedance ground: P_imp / P_rigid
            kb = np.broadcast_to(k, out.shape)[rad]
            out[rad] *= self.ground_ratio(kb * self.c / (2 * np.pi), ke[rad] / kb)
        return out

    @classmethod
    def build(cls, name: str, section_for, ke_max: float, n: int = 120, c: float = 343.0, rho: float = 1.21,
              ground="rigid", directivity_freqs=(250.0, 1000.0, 4000.0), progress=None,
              multiplier: float = 1.0, ratio_freqs=(), ratio_nu=GROUND_RATIO_NU):
        """Tabulate with the BEM. ``section_for(freq)`` returns ``(Section, vn)`` meshed for that
        frequency (vn: per element normal velocity for a unit vertical velocity). The k_e grid is
        geometric from ke_max/300 to ke_max, plus 0. ``multiplier``: identical incoherent copies
        (2 for the two rails).

        ``ground``: None, "rigid" or a :class:`slabtrack.bem.ImpedanceGround`. With an impedance
        ground the ``k_e`` table is the rigid ground's, the ratio ``P_impedance / P_rigid`` is
        solved at ``ratio_freqs`` (Hz) x ``ratio_nu`` (``k_e / k``) with :func:`slabtrack.bem.tabulate`
        (one frequency, one mesh per row) and the directivity with the impedance ground."""
        from .bem import ImpedanceGround, tabulate

        impedance = isinstance(ground, ImpedanceGround)
        table_ground = "rigid" if impedance else ground
        ke = np.concatenate([[0.0], np.geomspace(ke_max / 300.0, ke_max, n)])
        P = np.zeros_like(ke)
        for i, kei in enumerate(ke[1:], start=1):
            freq = kei * c / (2 * np.pi)
            sec, vn = section_for(freq)
            P[i] = multiplier * sec.solve(freq, 0.0, vn, ground=table_ground, c=c, rho=rho).power
            if progress is not None:
                progress.update(1)
        rf = np.asarray(ratio_freqs if impedance else (), dtype=float)
        nu = np.asarray(ratio_nu, dtype=float) if impedance else np.zeros(0)
        ratio = np.ones((rf.size, nu.size))
        if impedance and (rf.size == 0 or np.any(np.diff(rf) <= 0) or np.any(np.diff(nu) <= 0)
                          or not (0 < nu[0] and nu[-1] <= 1)):
            raise ParameterError("ratio_freqs", "increasing frequencies (Hz) and increasing k_e/k in (0, 1] "
                                 "for an impedance ground", (ratio_freqs, ratio_nu))
        for i, f in enumerate(rf):
            sec, vn = section_for(f)
            kes = (2 * np.pi * f / c) * nu
            p_imp = tabulate(sec, f, kes, vn, ground=ground, c=c, rho=rho).power[:, 0]
            p_rig = tabulate(sec, f, kes, vn, ground="rigid", c=c, rho=rho).power[:, 0]
            ratio[i] = p_imp / p_rig
            if progress is not None:
                progress.update(1)
        angles = np.linspace(0.0, np.pi, 181)  # 1 degree: the slab's lobes at 4 kHz are a few degrees wide
        dfreq = np.asarray(directivity_freqs, dtype=float)
        D = np.zeros((dfreq.size, angles.size))
        for j, f in enumerate(dfreq):
            sec, vn = section_for(f)
            R = 50.0 * c / f + 10.0
            rec = np.column_stack([R * np.cos(angles), R * np.sin(angles) + 1e-3])
            p = sec.solve(f, 0.0, vn, receivers=rec, ground=ground, c=c, rho=rho).receiver_pressure
            D[j] = np.abs(p) ** 2 / np.mean(np.abs(p) ** 2)
        if impedance:
            return cls(name, ke, P, c, rho, dfreq, angles, D, ground=repr(ground), ratio_freqs=rf, ratio_nu=nu,
                       ratio=ratio)
        return cls(name, ke, P, c, rho, dfreq, angles, D)


def unit_force_power(track, speed: float, freq: float, rail: RadiationTable, slab: RadiationTable,
                     bands) -> dict:
    """Band powers radiated by a unit harmonic load moving at ``speed`` [W per N^2 complex
    amplitude]: ``{"rail": (n_bands,), "slab": (n_bands,)}`` in the bands of the radiated
    (Doppler-shifted) frequencies (module docstring, step 3)."""
    m = track.moving_spectrum(speed, freq)
    omega = m.omega[:, None]
    kx = m.wavenumbers
    edges_lo, edges_hi = np.asarray(bands.lower), np.asarray(bands.upper)
    f_rad = np.abs(np.broadcast_to(omega, kx.shape)) / (2 * np.pi)
    idx = np.searchsorted(edges_hi, f_rad)  # band of each radiated frequency
    inside = (idx < edges_hi.size)
    inside &= f_rad >= edges_lo[np.minimum(idx, edges_hi.size - 1)]
    # Only components radiating into the bands count (the parametric sidebands f + n v/L and the
    # Doppler shift carry others outside), so the radiation tables need k_e up to the top band.
    om = np.broadcast_to(omega, kx.shape)[inside]
    wgt = np.broadcast_to(m.weight[:, None] / (2 * np.pi), kx.shape)[inside]
    out = {}
    for name, amp, table in (("rail", m.rail, rail), ("slab", m.slab, slab)):
        contrib = wgt * om ** 2 * np.abs(amp[inside]) ** 2 * table.power_25d(om, kx[inside])
        out[name] = np.bincount(idx[inside], weights=contrib, minlength=edges_hi.size)[:edges_hi.size]
    return out


def _wheelsets(table) -> list[list[str]]:
    """Column suffixes grouped by wheelset: contacts on rails 0 and 1 of one wheelset together
    (the full vehicle's order), a single contact alone."""
    names = [c[len("contact_force"):] for c in table.columns if c.startswith("contact_force")]
    rails = (table.attrs.get("vehicle") or {}).get("contact_rails")
    if rails is not None and len(rails) == len(names) and len(names) > 1 and max(rails) == 1:
        return [names[i:i + 2] for i in range(0, len(names), 2)]
    return [[s] for s in names]


def open_on_ground(nodes, tol: float = 1e-9) -> np.ndarray:
    """The counter-clockwise polygon ``nodes`` without its run of elements on the ground z = 0,
    as the open chain from the right end of the ground contact round to its left end (the BEM's
    ``closed=False`` form: the rigid ground closes it, through the image source)."""
    V = np.asarray(nodes, dtype=float)
    n = len(V)
    z0 = np.abs(V[:, 1]) <= tol
    on = z0 & np.roll(z0, -1)                          # element i: node i -> node i + 1
    if not on.any() or on.all():
        raise ParameterError("nodes", "a section standing on the ground (one run of edges on z = 0)",
                             f"{int(on.sum())} of {n} edges on z = 0")
    last = int(np.flatnonzero(on & ~np.roll(on, -1))[0])   # last element of the ground run
    first = int(np.flatnonzero(on & ~np.roll(on, 1))[0])   # its first element
    if np.count_nonzero(on & ~np.roll(on, 1)) != 1:
        raise ParameterError("nodes", "one contact with the ground", "several")
    idx, j = [], (last + 1) % n
    while True:
        idx.append(j)
        if j == first:
            break
        j = (j + 1) % n
    return V[idx]


def default_sections(track_spec, c: float = 343.0):
    """``(rail_section_for, slab_section_for)``: functions of the frequency returning a meshed BEM
    Section and its normal velocity for unit vertical velocity, both standing on a rigid plane
    (the image source of :mod:`slabtrack.bem`).

    The rail: one 60 kg/m profile standing on the slab top, taken as a rigid plane; the power of
    the two rails is twice this (their mutual interaction, small where the 1.5 m between them is
    more than a wavelength, i.e. above about 250 Hz, is left out). The slab: the default slab
    cross-section on the rigid ground, its top and sides moving with the slab."""
    from .bem import Section
    from .sections import slab_section, uic60_rail_profile

    width = 2.0 * float(track_spec["slab.width_half"])
    thickness = float(track_spec["slab.thickness"])
    rail_nodes = open_on_ground(uic60_rail_profile())
    slab_nodes = open_on_ground(slab_section(width, thickness, max_element_length=0.05).nodes)

    def make(nodes, freq, floor_hz):
        # At least 6 elements per wavelength (and the geometry's own nodes).
        sec = Section(nodes, closed=False).refined(c / max(freq, floor_hz) / 6.0)
        return sec, sec.normals[:, 1].astype(complex)

    return (lambda f: make(rail_nodes, f, 500.0)), (lambda f: make(slab_nodes, f, 100.0))


def ground_ratio_freqs(bands) -> np.ndarray:
    """Frequencies (Hz) of the impedance-ground ratio table: every third one-third-octave centre
    (octaves) from the lowest band, and the highest band's centre."""
    centres = np.asarray(bands.centre, dtype=float)
    return np.unique(np.concatenate([centres[::3], centres[-1:]]))


def noise_from_results(results: str | os.PathLike, out: str | os.PathLike | None = None, *, track=None,
                       speed: float | None = None, points_per_band: int = POINTS_PER_BAND,
                       band_range=BAND_RANGE_HZ, progress: bool = False, tables: Mapping | None = None,
                       ground_flow_resistivity: float | None = None) -> dict:
    """The noise chain on a result directory / file (module docstring). Returns a dict of arrays
    and levels; writes ``noise.json``, ``noise_bands.csv``, plots and ``noise_report.html`` into
    ``out`` when given. ``tables`` may hold prebuilt ``{"rail": RadiationTable, "slab": ...}``.

    ``ground_flow_resistivity`` (Pa s/m^2): the ground beside the slab is a locally reacting
    Delany-Bazley ground of this flow resistivity instead of a rigid plane (the slab's BEM; the
    rail stands on the slab top, which stays rigid). Default None: rigid, as before."""
    from .acoustics import a_weighted_total, a_weighting
    from .bands import third_octave_bands
    from .results import read_results
    from .track import Track

    table = read_results(results)
    if not table.attrs.get("complete", True):
        raise ParameterError("results", "a complete run", os.fspath(results),
                             note="the log is marked incomplete: its spectra would describe a stopped run")
    spec = track.spec if track is not None else None
    if spec is None:
        from .params import TrackSpec
        doc = table.attrs.get("track")
        spec = TrackSpec.from_dict(doc) if isinstance(doc, dict) else TrackSpec.default()
    trk = track if track is not None else Track(spec)
    v = float(speed if speed is not None else table.attrs.get("speed_m_per_s", table.attrs.get("speed", 0.0)))
    if not (math.isfinite(v) and v > 0):
        raise ParameterError("speed", "the run's speed > 0 m/s (in its metadata, or given)", v)
    bands = third_octave_bands(*band_range)
    n_b = len(bands)
    ground = None
    if ground_flow_resistivity is not None:
        from .bem import ImpedanceGround
        try:
            ground = ImpedanceGround.delany_bazley(ground_flow_resistivity)
        except ParameterError:
            raise ParameterError("ground_flow_resistivity", "a finite flow resistivity > 0 in Pa s/m^2",
                                 ground_flow_resistivity) from None
    ratio_freqs = ground_ratio_freqs(bands) if ground is not None else np.zeros(0)
    # Load frequencies: points_per_band geometric points per band, each standing for df.
    f_pts, lo_edge, hi_edge = [], [], []
    for lo, hi in zip(bands.lower, bands.upper):
        e = np.geomspace(lo, hi, points_per_band + 1)
        f_pts += list(np.sqrt(e[:-1] * e[1:]))
        lo_edge += list(e[:-1])
        hi_edge += list(e[1:])
    f_pts, lo_edge, hi_edge = np.array(f_pts), np.array(lo_edge), np.array(hi_edge)
    df = hi_edge - lo_edge
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=f_pts.size + (0 if tables else 2 * 121 + ratio_freqs.size), desc="noise", unit="solve",
                   leave=False)
    if tables is None:
        rail_for, slab_for = default_sections(spec)
        ke_max = 2 * np.pi * bands.upper[-1] / 343.0  # the top band's edge: nothing above is counted
        slab_ground = {} if ground is None else {"ground": ground, "ratio_freqs": ratio_freqs}
        tables = {"rail": RadiationTable.build("rail", rail_for, ke_max, progress=bar, multiplier=RAILS),
                  "slab": RadiationTable.build("slab", slab_for, ke_max, progress=bar, **slab_ground)}
    # Unit-load band powers W1[source][f, band].
    W1 = {"rail": np.zeros((f_pts.size, n_b)), "slab": np.zeros((f_pts.size, n_b))}
    for i, f in enumerate(f_pts):
        res = unit_force_power(trk, v, f, tables["rail"], tables["slab"], bands)
        W1["rail"][i], W1["slab"][i] = res["rail"], res["slab"]
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    # Force spectra per wheelset, on the load-frequency points.
    t = table["time"].to_numpy()
    groups = _wheelsets(table)
    power = {"rail": np.zeros(n_b), "slab": np.zeros(n_b)}
    per_wheelset = []
    force_spectra = []
    unit_roughness = []
    for g in groups:
        fs, S = None, None
        for s in g:
            fi, Si = force_psd(t, table[f"contact_force{s}"].to_numpy())
            fs, S = fi, (Si if S is None else S + Si)
        S = S / len(g)
        # The force's mean square in each load-frequency interval: the PSD integrated over it
        # (trapezoid on the Welch grid, split at the interval ends), so a line is counted whole.
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(fs))])
        ms = np.interp(hi_edge, fs, cum) - np.interp(lo_edge, fs, cum)
        force_spectra.append((fs, S))
        # Per unit roughness: |F/r|^2 = S_F / S_r at the load frequencies (from the logged roughness
        # at the contact; absent for a smooth rail or a CAN log).
        col = f"roughness{g[0]}"
        if col in table.columns and np.ptp(table[col].to_numpy()) > 0:
            fr, Sr = force_psd(t, table[col].to_numpy())
            cr = np.concatenate([[0.0], np.cumsum(0.5 * (Sr[1:] + Sr[:-1]) * np.diff(fr))])
            ms_r = np.interp(hi_edge, fr, cr) - np.interp(lo_edge, fr, cr)
            with np.errstate(divide="ignore", invalid="ignore"):
                H2 = np.where(ms_r > 0, ms / ms_r, np.nan)
            unit_roughness.append({k: H2[:, None] * W1[k] for k in W1})
        ws = {k: (2.0 * ms) @ W1[k] for k in W1}
        per_wheelset.append(ws)
        for k in power:
            power[k] += ws[k]
    total = power["rail"] + power["slab"]
    with np.errstate(divide="ignore"):
        L = {k: 10 * np.log10(np.maximum(p, 1e-300) / W_REF) for k, p in {**power, "total": total}.items()}
    A = a_weighting(bands.centre)
    LA = {k: float(a_weighted_total(L[k], bands.centre)) for k in L}
    ground_doc = {"rail": getattr(tables["rail"], "ground", "rigid"), "slab": getattr(tables["slab"], "ground", "rigid"),
                  "flow_resistivity_Pa_s_per_m2": None if ground is None else float(ground.flow_resistivity)}
    result = {"bands": bands, "power_W": {**power, "total": total}, "Lw_dB": L, "LwA_dB": LA, "ground": ground_doc,
              "unit_force_W_per_N2": W1, "load_freqs_Hz": f_pts, "load_df_Hz": df,
              "force_psd": force_spectra, "wheelsets": groups, "speed_m_per_s": v, "tables": tables,
              "a_weighting_dB": A, "per_wheelset": per_wheelset,
              # W per m^2 of complex roughness amplitude at each load frequency (rows) into each
              # band (columns), wheelsets averaged; None without a logged roughness.
              "unit_roughness_W_per_m2": ({k: np.nanmean([u[k] for u in unit_roughness], axis=0) for k in W1}
                                          if unit_roughness else None)}
    result["passby"] = _passby(result, trk, table)
    if out is not None:
        result["files"] = _write(result, Path(out), table)
    return result


#: Length of the passing unit [m] for the pass-by (front to rear): a high-speed EMU car, about
#: 25 m (assumption; give ``train_length`` for another unit). The wheelsets sit centred in it.
TRAIN_LENGTH_M = 25.0
#: Heights of the sources above the top of rail [m]: the rail (its centroid, about 0.08 m below the
#: head) and the slab top (rail height 0.172 m plus a 0.01 m pad below the rail top).
RAIL_SOURCE_Z, SLAB_SOURCE_Z = -0.08, -0.182


def _directivity(table: RadiationTable):
    """``D(freq, theta, phi)`` for acoustics.passby from the BEM far-field pattern at kx = 0
    (vertical plane; the axial dependence of a line source is not modelled)."""
    if table.directivity.size == 0:
        return None
    fd, ang, pat = table.directivity_freqs, table.angles, table.directivity

    def D(freq, theta, phi):
        f = np.asarray(freq, dtype=float).reshape(-1, 1)
        j = np.argmin(np.abs(np.log(f / fd[None, :])), axis=1)
        a = np.clip(np.asarray(phi, dtype=float), 0.0, np.pi)
        return np.stack([np.interp(a, ang, pat[jj]) for jj in j])

    return D


def _passby(result: dict, track, table, train_length: float = TRAIN_LENGTH_M) -> dict:
    """ISO 3095 pass-by per position: rail and slab powers of each wheelset spread by the decay
    rates, moving at the speed (acoustics.rail_passby), summed as incoherent sources."""
    from .acoustics import ISO3095_POSITIONS, rail_passby

    bands = result["bands"]
    v = result["speed_m_per_s"]
    offsets = np.asarray((table.attrs.get("vehicle") or {}).get("contact_offsets_m") or [0.0], dtype=float)
    groups = result["wheelsets"]
    off = np.array([offsets[2 * i] if len(offsets) == 2 * len(groups) else offsets[min(i, len(offsets) - 1)]
                    for i in range(len(groups))])
    span = -off.min() if off.size else 0.0
    x_w = (train_length - span) / 2.0 - off                       # behind the train front
    # Decay rates in the noise bands (EN 15461 computation of the core; below 100 Hz the 100 Hz value).
    rates = {}
    for which in ("rail", "slab"):
        dr = track.decay_rate(which=which)
        rates[which] = np.interp(np.log(bands.centre), np.log(np.asarray(dr.centres)), np.asarray(dr.rate))
    out = {}
    for pos, (d, hgt) in ISO3095_POSITIONS.items():
        parts = []
        for which, z in (("rail", RAIL_SOURCE_Z), ("slab", SLAB_SOURCE_Z)):
            wp = np.array([ws[which] for ws in result["per_wheelset"]])
            parts.append(rail_passby(x_w, wp, rates[which], v, train_length=train_length, bands=bands, receiver=pos,
                                     source_z=z, directivity=_directivity(result["tables"][which])))
        # Incoherent sum of rail and slab on a common time grid.
        t = parts[0].t
        pA = sum(np.interp(t, p.t, 10 ** (p.LpA / 10.0)) for p in parts)
        Tp = parts[0].T_p
        in_tp = (t >= 0) & (t <= Tp)
        laeq = 10 * np.log10(sum(10 ** (p.LpAeq_Tp / 10) for p in parts))
        tel = 10 * np.log10(sum(10 ** (p.TEL / 10) for p in parts))
        out[pos] = {"distance_m": d, "height_m": hgt, "t": t, "LpA": 10 * np.log10(pA), "LpAeq_Tp": float(laeq),
                    "TEL": float(tel), "rail": parts[0], "slab": parts[1], "T_p": Tp, "in_Tp": in_tp}
    return out


def _write(result: dict, out: Path, table) -> list:
    """noise_bands.csv, noise.json, the plots and noise_report.html."""
    from .plots import plot_noise

    out.mkdir(parents=True, exist_ok=True)
    bands = result["bands"]
    files = []
    rows = ["band_nominal_Hz,centre_Hz,Lw_rail_dB,Lw_slab_dB,Lw_total_dB,A_weighting_dB,"
            "W_rail_per_N2,W_slab_per_N2,W_rail_per_m2_roughness,W_slab_per_m2_roughness"]
    W1 = result["unit_force_W_per_N2"]
    Wr = result["unit_roughness_W_per_m2"]
    f_pts = result["load_freqs_Hz"]
    for b in range(len(bands)):
        # A unit force (or roughness) amplitude at the band's centre point: its power, all bands.
        j = int(np.argmin(np.abs(np.log(f_pts / bands.centre[b]))))
        per_r = (Wr["rail"][j].sum(), Wr["slab"][j].sum()) if Wr is not None else (float("nan"),) * 2
        rows.append(",".join(f"{x:.8g}" for x in (bands.nominal[b], bands.centre[b], result["Lw_dB"]["rail"][b],
                                                  result["Lw_dB"]["slab"][b], result["Lw_dB"]["total"][b],
                                                  result["a_weighting_dB"][b], W1["rail"][j].sum(),
                                                  W1["slab"][j].sum(), *per_r)))
    (out / "noise_bands.csv").write_text("\n".join(rows) + "\n")
    files.append(out / "noise_bands.csv")
    pb = result["passby"]
    doc = {
        "units": {"Lw": "dB re 1e-12 W", "LwA": "dB(A) re 1e-12 W", "LpAeq_Tp": "dB(A) re 2e-5 Pa",
                  "TEL": "dB(A) re 2e-5 Pa", "W_per_N2": "W per N^2 of complex force amplitude"},
        "speed_m_per_s": result["speed_m_per_s"], "source": table.attrs.get("source") or table.attrs.get("created"),
        "bands_nominal_Hz": bands.nominal.tolist(), "Lw_dB": {k: v.tolist() for k, v in result["Lw_dB"].items()},
        "LwA_dB": result["LwA_dB"], "passby": {k: {q: (v[q] if not isinstance(v[q], np.ndarray) else None)
                                                   for q in ("LpAeq_Tp", "TEL", "distance_m", "height_m")}
                                               for k, v in pb.items()},
        "welch": {"window": "hann", "segment_s": WELCH_SEGMENT_S, "overlap": 0.5, "mean_removed": True},
        "wheelsets": result["wheelsets"],
        # the BEM's ground plane beside rail (the slab top) and slab; the pass-by propagation
        # (acoustics.rail_passby) assumes a reflecting ground in either case
        "ground": result["ground"],
    }
    (out / "noise.json").write_text(json.dumps(doc, indent=1) + "\n")
    files.append(out / "noise.json")
    files += plot_noise(result, out)
    files.append(_html(result, out, files))
    return files


def _html(result: dict, out: Path, files: list) -> Path:
    bands = result["bands"]
    rows = "".join(f"<tr><td>{bands.nominal[b]:g}</td><td>{result['Lw_dB']['rail'][b]:.1f}</td>"
                   f"<td>{result['Lw_dB']['slab'][b]:.1f}</td><td>{result['Lw_dB']['total'][b]:.1f}</td></tr>"
                   for b in range(len(bands)))
    pb = "".join(f"<tr><td>{k}</td><td>{v['distance_m']:g} m / {v['height_m']:g} m</td>"
                 f"<td>{v['LpAeq_Tp']:.1f}</td><td>{v['TEL']:.1f}</td></tr>" for k, v in result["passby"].items())
    imgs = "".join(f'<img src="{Path(f).name}" style="max-width:48%">' for f in files if str(f).endswith(".png"))
    la = result["LwA_dB"]
    html = f"""<!doctype html><html><head><meta charset="utf-8"><title>slabtrack noise report</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:1200px}}table{{border-collapse:collapse;font-size:90%}}
td,th{{border:1px solid #bbb;padding:2px 6px;text-align:right}}</style></head><body>
<h1>Rolling noise of the slab track</h1>
<p>Speed {result['speed_m_per_s'] * 3.6:.0f} km/h; {len(result['wheelsets'])} wheelset(s). Sound power (A-weighted,
{bands.nominal[0]:g}-{bands.nominal[-1]:g} Hz): rail {la['rail']:.1f} dB(A), slab {la['slab']:.1f} dB(A),
total {la['total']:.1f} dB(A) re 1 pW.</p>
<h2>Pass-by (ISO 3095 positions)</h2><table><tr><th>position</th><th>distance / height</th>
<th>L<sub>pAeq,Tp</sub> dB(A)</th><th>TEL dB(A)</th></tr>{pb}</table>
<div>{imgs}</div>
<h2>Sound power per one-third octave (dB re 1 pW)</h2><table><tr><th>band Hz</th><th>rail</th><th>slab</th>
<th>total</th></tr>{rows}</table>
<p>Method: docs/noise.md (contact-force PSD by Welch, moving-load wavenumber spectra of the core, 2.5D BEM).</p>
</body></html>"""
    path = out / "noise_report.html"
    path.write_text(html)
    return path
