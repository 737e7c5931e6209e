"""Validation of the product (slabtrack: C++ core + Python layer) against the independent
finite-element reference model tests/python/fe_track.py (FETrack).

The FE model is a long FINITE track of ordinary beam elements with absorbing ends, solved
directly per frequency (and time-stepped for the moving load); it shares no machinery with
the product's infinite-periodic (Floquet / Fourier) solution. It is validated on its own in
test_fe_reference.py. Report: docs/validation.md; plots: docs/validation/*.png.

Geometry: product x (m) is measured from the start of cell 0 (slab 0 on [0, 6.45], fasteners
at 0.3 + 0.65 k); the FE uses global x from its left end, and its cell j0 (near the middle of
the FE track) plays the product's cell 0: x_FE = x + j0 * L.

"Away from sharp peaks", precisely: a frequency is left out of a receptance check only if
the FE reference itself is not converged there with respect to its track length, i.e. the
FE result on the track used (n cells) and on a track 20 cells longer differ by more than
REFERENCE_CONVERGED_TOL. End reflections of the finite track are the FE's only error that
grows at lightly damped peaks. The default FE mesh's own error is small except at 4.6-5 kHz,
where it reaches ~1e-2 at deep minima of the slab response and ~8e-3 for far rail transfers;
the spot check against a refined FE below shows that these residuals are the FE's. At most MAX_EXCLUDED_FRACTION of
the frequencies of one curve may be left out, so the check cannot pass by excluding.

Conventions: exp(+i w t), displacement and force positive down, receptances m/N.
Run: cd /work/main && PYTHONPATH=python_harness .venv/bin/python -m pytest \
     tests/python/test_fe_validation.py -q
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from fe_track import FETrack, timoshenko_pinned_pinned_frequency
from slabtrack import Track
from validation_plots import moving_load_plot, receptance_plot

# --------------------------------------------------------------------------------------
# tolerances (relative unless stated)
# --------------------------------------------------------------------------------------
# brief: product vs FE receptances within 2 %; the FE's own error is <= 1.5e-3 (track
# length, 31 cells) plus the default mesh's error, <= 1.1e-2 at 4.6-5 kHz (slab at a deep
# minimum; measured against a refined FE), so 2 % is a fair acceptance.
RECEPTANCE_TOL = 0.02
# a frequency counts as "at a sharp peak" (and is left out) if the FE reference changes by
# more than this when the FE track is made 20 cells longer: a quarter of the tolerance.
REFERENCE_CONVERGED_TOL = 0.005
# guard against excluding so much that the check becomes empty: at most 5 % of a curve.
MAX_EXCLUDED_FRACTION = 0.05
# extrema located by both models (Brent search, 0.01 Hz): within 0.2 % in frequency -- a
# quarter of a relative half-power bandwidth of the sharpest peak (pinned-pinned, ~1 %);
# the FE's own location error is < 1e-4 (converged p-elements, end reflections < 1.5e-3).
PEAK_FREQ_TOL = 2e-3
# the damped mid-span peak vs the undamped closed-form Timoshenko pinned-pinned frequency:
# the peak of a damped response lies within a fraction of the half-power width (rail loss
# 0.01 and the pads, nearly at rest at this bay mode -> width ~1 %).
PP_CLOSED_FORM_TOL = 0.01
# spot check against a refined FE (81 cells, rail p=6 with 8 elements per bay, slab p=7 at
# spacing/16): that FE's own error is <= 3e-9 (81 vs 61 cells changes it by 3e-7 -> 3e-9;
# a further mesh refinement by < 1e-9), so 1e-6 still leaves a factor > 100.
SPOT_TOL = 1e-6
# brief: moving harmonic load, product vs time-stepped FE within 3 %; the FE's time-step
# error (64 steps per period) is 1.5e-4 (rail) and 7e-3 (slab, relative to its maximum).
MOVING_TOL = 0.03
# the time-stepped FE is a valid steady-state reference only if its envelope repeats from
# cell to cell (no left-over transients): spread relative to the maximum.
MOVING_SPREAD_TOL = 3e-3

# --------------------------------------------------------------------------------------
# set-up
# --------------------------------------------------------------------------------------
FREQS = np.geomspace(10.0, 5000.0, 80)          # Hz, the receptance grid of check (a)
N_CELLS = 31                                     # FE cells, default track (fe_track docs)
N_CELLS_CONTINUOUS = 61                          # continuous slab: 31 cells leave 3 % in
#                                                  the slab receptance at 1.55 kHz (measured)
N_CELLS_EXTRA = 20                               # longer FE track for the convergence mask

BASE = Track.default().spec
L = BASE.cell_length                             # 6.5 m
SLAB_LENGTH = BASE["slab.length"]                # 6.45 m
X_FASTENER = BASE.middle_fastener                # 2.9 m: fastener near the slab middle
X_MIDSPAN = BASE.middle_midspan                  # 3.225 m: mid-span of the middle bay
X_END_FASTENER = BASE.fastener_positions[-1]     # 6.15 m: last fastener of the slab
X_END_BAY = 0.5 * (X_END_FASTENER + L + BASE.fastener_positions[0])  # 6.475 m: over the gap
BAY = BASE["fastener.spacing"]                   # 0.65 m


def _rel(a, b):
    return np.abs(np.asarray(a) / np.asarray(b) - 1.0)


@functools.lru_cache(maxsize=None)
def _fe(spec, n_cells, **mesh):
    return FETrack(spec.to_dict(), n_cells=n_cells, **mesh)


@functools.lru_cache(maxsize=None)
def _track(spec):
    return Track(spec)


def _fe_response(spec, n_cells, x_load, x_rail, x_slab, freqs, **mesh):
    """FE receptances for product coordinates (cell j0 = n_cells // 2 is product cell 0)."""
    fe = _fe(spec, n_cells, **mesh)
    x0 = (n_cells // 2) * fe.cell_length
    assert fe.cell_length == pytest.approx(_track(spec).cell_length)
    return fe.frequency_response(x0 + x_load, freqs, x_rail=np.asarray(x_rail) + x0,
                                 x_slab=np.asarray(x_slab) + x0)


@functools.lru_cache(maxsize=None)
def _case(spec, n_cells, x_load, x_rail, x_slab, freqs=tuple(FREQS), product_spec=None):
    """Product and FE receptances (and the longer-track FE for the convergence mask)."""
    freqs = np.asarray(freqs)
    tr = _track(product_spec or spec)
    rail = tr.rail_receptance(x_load, list(x_rail), freqs) if x_rail else np.empty((len(freqs), 0))
    slab = tr.slab_receptance(x_load, list(x_slab), freqs) if x_slab else np.empty((len(freqs), 0))
    fe_r, fe_s = _fe_response(spec, n_cells, x_load, x_rail, x_slab, freqs)
    ck_r, ck_s = _fe_response(spec, n_cells + N_CELLS_EXTRA, x_load, x_rail, x_slab, freqs)
    return dict(freqs=freqs, rail=rail, slab=slab, fe_rail=fe_r, fe_slab=fe_s,
                check_rail=ck_r, check_slab=ck_s)


def _masks(curves):
    """Frequencies at which the FE reference is not converged in track length (excluded)."""
    return [_rel(ref, check) > REFERENCE_CONVERGED_TOL for _, _, ref, check in curves]


def _plot_curves(plot, title, freqs, curves):
    receptance_plot(plot, title, freqs, [(lab, p, r) for lab, p, r, _ in curves],
                    tol=RECEPTANCE_TOL, excluded=_masks(curves))


def _check_curves(name, freqs, curves, plot=None, title=""):
    """curves: (label, product, FE, FE on the longer track). Plot first, then assert."""
    masks = _masks(curves)
    if plot:
        _plot_curves(plot, title, freqs, curves)
    report = []
    for (label, prod, ref, _), excl in zip(curves, masks):
        err = _rel(prod, ref)
        worst_all = float(err.max())
        worst = float(err[~excl].max())
        report.append((label, worst, float(freqs[~excl][np.argmax(err[~excl])]), int(excl.sum()),
                       worst_all))
    print(f"\n{name}: " + "; ".join(f"{lab}: max err {w:.2e} at {f:.0f} Hz, {n} of {len(freqs)} "
                                    f"excluded (max incl. excluded {wa:.2e})"
                                    for lab, w, f, n, wa in report))
    for label, worst, f_worst, n_excl, _ in report:
        assert n_excl <= MAX_EXCLUDED_FRACTION * len(freqs), (name, label, n_excl)
        assert worst < RECEPTANCE_TOL, (name, label, worst, f_worst)


# --------------------------------------------------------------------------------------
# (a) default track (separate slabs): point and transfer receptances, 10 Hz - 5 kHz
# --------------------------------------------------------------------------------------
POINT_CASES = {
    # name: (load = response point, slab point under the load, plot file, title)
    "fastener": (X_FASTENER, X_FASTENER, "receptance_fastener.png",
                 f"Default track: point receptance over a fastener near the slab middle "
                 f"(x = {X_FASTENER:g} m)"),
    "midspan": (X_MIDSPAN, X_MIDSPAN, "receptance_midspan.png",
                f"Default track: point receptance at mid-span of the middle bay "
                f"(x = {X_MIDSPAN:g} m)"),
    "slab_end_fastener": (X_END_FASTENER, X_END_FASTENER, None, ""),
}


@pytest.mark.parametrize("name", list(POINT_CASES))
def test_default_track_point_receptance(name):
    x, xs, plot, title = POINT_CASES[name]
    c = _case(BASE, N_CELLS, x, (x,), (xs,))
    _check_curves(f"point receptance {name}", c["freqs"], [
        ("rail", c["rail"][:, 0], c["fe_rail"][:, 0], c["check_rail"][:, 0]),
        ("slab under the load", c["slab"][:, 0], c["fe_slab"][:, 0], c["check_slab"][:, 0]),
    ], plot=plot, title=title)


def test_default_track_receptance_at_the_slab_end():
    """The last fastener of a slab (6.15 m) and the bay across the joint gap (load over the
    gap, 6.475 m; slab response at both slab ends facing the gap, 6.45 m and 6.5 m)."""
    a = _case(BASE, N_CELLS, X_END_FASTENER, (X_END_FASTENER,), (X_END_FASTENER,))
    b = _case(BASE, N_CELLS, X_END_BAY, (X_END_BAY,), (SLAB_LENGTH, L))
    _check_curves("slab end", a["freqs"], [
        (f"rail, last fastener {X_END_FASTENER:g} m", a["rail"][:, 0], a["fe_rail"][:, 0],
         a["check_rail"][:, 0]),
        (f"slab under it", a["slab"][:, 0], a["fe_slab"][:, 0], a["check_slab"][:, 0]),
        (f"rail, over the gap {X_END_BAY:g} m", b["rail"][:, 0], b["fe_rail"][:, 0],
         b["check_rail"][:, 0]),
        ("slab end 6.45 m (load over gap)", b["slab"][:, 0], b["fe_slab"][:, 0],
         b["check_slab"][:, 0]),
        ("next slab start 6.5 m (load over gap)", b["slab"][:, 1], b["fe_slab"][:, 1],
         b["check_slab"][:, 1]),
    ], plot="receptance_slab_end.png",
        title="Default track: near the slab end (last fastener; load over the joint gap)")


TRANSFER_LOAD = X_MIDSPAN
TRANSFER_RAIL = (X_MIDSPAN + BAY, X_MIDSPAN + 5 * BAY, X_MIDSPAN + 13 * BAY)  # 1, 5, 13 bays
TRANSFER_SLAB = (X_MIDSPAN, L + BASE.fastener_positions[0], SLAB_LENGTH)      # under, next, end


def test_default_track_transfer_receptances():
    """Rail transfer receptances 1, 5 (over the gap) and 13 bays (on the next slab) from a
    mid-span load, and slab receptances: under the load, at the first fastener of the
    next slab, and at the far end of the loaded slab."""
    c = _case(BASE, N_CELLS, TRANSFER_LOAD, TRANSFER_RAIL, TRANSFER_SLAB)
    rail_curves = [(f"rail at {x - TRANSFER_LOAD:.2f} m ({x:g})", c["rail"][:, i],
                    c["fe_rail"][:, i], c["check_rail"][:, i])
                   for i, x in enumerate(TRANSFER_RAIL)]
    slab_curves = [(f"slab at {x:g} m", c["slab"][:, i], c["fe_slab"][:, i], c["check_slab"][:, i])
                   for i, x in enumerate(TRANSFER_SLAB)]
    _plot_curves("rail_transfer.png", f"Default track: rail transfer receptances, load at "
                 f"mid-span x = {TRANSFER_LOAD:g} m", c["freqs"], rail_curves)
    _plot_curves("slab_transfer.png", f"Default track: slab receptances for a rail load at "
                 f"x = {TRANSFER_LOAD:g} m (under the load, next slab's first fastener, slab end)",
                 c["freqs"], slab_curves)
    _check_curves("transfer receptances", c["freqs"], rail_curves + slab_curves)


SPOT_FREQS = (63.0, 230.0, 944.0, 1600.0, 2600.0, float(FREQS[-2]), 5000.0)
SPOT_CASES = {
    # load: (rail points, slab points) -- including the points where the default-mesh FE
    # differs most from the product in the 2 % checks (slab under a fastener load at
    # 4.6 kHz, rail 13 bays away at 5 kHz)
    "last fastener": (X_END_FASTENER, (X_END_FASTENER, X_END_BAY, X_MIDSPAN, X_MIDSPAN + 15 * BAY),
                      (X_END_FASTENER, L + BASE.fastener_positions[0])),
    "fastener": (X_FASTENER, (X_FASTENER, X_FASTENER + 13 * BAY), (X_FASTENER,)),
}


@pytest.mark.parametrize("case", list(SPOT_CASES))
def test_high_accuracy_spot_check_against_refined_fe(case):
    """A few frequencies against a refined, longer FE: the product is exact to the FE's
    (much smaller) discretisation error, which the 2 % checks above cannot show; the
    differences seen there at 4.6-5 kHz are the default FE mesh's error."""
    x_load, x_rail, x_slab = SPOT_CASES[case]
    freqs = np.array(SPOT_FREQS)
    tr = _track(BASE)
    rail = tr.rail_receptance(x_load, list(x_rail), freqs)
    slab = tr.slab_receptance(x_load, list(x_slab), freqs)
    fe_r, fe_s = _fe_response(BASE, 81, x_load, x_rail, x_slab, freqs,
                              rail_elements_per_span=8, rail_order=6,
                              slab_element_length=BAY / 16, slab_order=7)
    err_r, err_s = _rel(rail, fe_r).max(), _rel(slab, fe_s).max()
    print(f"\nrefined-FE spot check, load at {x_load:g} m: rail {err_r:.2e}, slab {err_s:.2e}")
    assert err_r < SPOT_TOL and err_s < SPOT_TOL, (err_r, err_s)


# --------------------------------------------------------------------------------------
# (b) resonance and anti-resonance frequencies located by both models
# --------------------------------------------------------------------------------------
EXTREMA = [
    # (name, point x (m), "max" | "min", bracket (Hz) containing exactly one extremum)
    ("rail-on-pad resonance, mid-span", X_MIDSPAN, "max", (150.0, 200.0)),
    ("slab-on-layer dip, mid-span", X_MIDSPAN, "min", (205.0, 228.0)),
    ("slab-on-layer peak, mid-span", X_MIDSPAN, "max", (228.0, 245.0)),
    ("slab-on-layer dip, last fastener", X_END_FASTENER, "min", (215.0, 236.0)),
    ("slab-on-layer peak, last fastener", X_END_FASTENER, "max", (236.0, 260.0)),
    ("pinned-pinned peak, mid-span", X_MIDSPAN, "max", (920.0, 975.0)),
    ("pinned-pinned dip, over a fastener", X_FASTENER, "min", (940.0, 975.0)),
    ("stop-band upper-edge peak, over a fastener", X_FASTENER, "max", (975.0, 1020.0)),
]


def _locate(fun, kind, bracket):
    sign = -1.0 if kind == "max" else 1.0
    res = minimize_scalar(lambda f: sign * math.log(abs(fun(f))), bounds=bracket,
                          method="bounded", options={"xatol": 0.01})
    return float(res.x)


@functools.lru_cache(maxsize=None)
def _extrema():
    tr = _track(BASE)
    fe = _fe(BASE, N_CELLS)
    x0 = (N_CELLS // 2) * L
    out = []
    for name, x, kind, bracket in EXTREMA:
        fp = _locate(lambda f: tr.rail_receptance(x, [x], [f])[0, 0], kind, bracket)
        ff = _locate(lambda f: fe.frequency_response(x0 + x, [f], x_rail=[x0 + x])[0][0, 0],
                     kind, bracket)
        out.append((name, bracket, fp, ff))
    return out


def test_resonance_frequencies_agree():
    rows = _extrema()
    print("\n" + "\n".join(f"{n}: slabtrack {fp:.2f} Hz, FE {ff:.2f} Hz, diff {fp / ff - 1:+.1e}"
                           for n, _, fp, ff in rows))
    for name, (lo, hi), fp, ff in rows:
        for f in (fp, ff):   # a genuine interior extremum, not the end of the bracket
            assert lo + 0.5 < f < hi - 0.5, (name, f)
        assert abs(fp / ff - 1.0) < PEAK_FREQ_TOL, (name, fp, ff)
    pp = dict((n, fp) for n, _, fp, _ in rows)["pinned-pinned peak, mid-span"]
    f_closed = timoshenko_pinned_pinned_frequency(dict(BASE.data["rail"]), BAY)
    print(f"closed-form Timoshenko pinned-pinned frequency {f_closed:.2f} Hz; "
          f"mid-span peak {pp:.2f} Hz ({pp / f_closed - 1:+.1e})")
    assert abs(pp / f_closed - 1.0) < PP_CLOSED_FORM_TOL


@pytest.mark.parametrize("region", ["pinned_pinned", "slab_layer"])
def test_receptances_on_a_dense_grid_through_the_peaks(region):
    """No exclusion at all: 1 Hz steps through the sharp features themselves."""
    if region == "pinned_pinned":
        freqs, pts, plot = np.arange(880.0, 1061.0, 1.0), (X_MIDSPAN, X_FASTENER), "pinned_pinned.png"
    else:
        freqs, pts, plot = np.arange(140.0, 301.0, 1.0), (X_MIDSPAN, X_END_FASTENER), "slab_layer_region.png"
    curves = []
    for x in pts:
        c = _case(BASE, N_CELLS, x, (x,), (), freqs=tuple(freqs))
        curves.append((f"rail point, x = {x:g} m", c["rail"][:, 0], c["fe_rail"][:, 0]))
    receptance_plot(plot, f"Default track: point receptances through the {region.replace('_', '-')} "
                          f"features, 1 Hz steps", freqs, curves, tol=RECEPTANCE_TOL)
    worst = max(float(_rel(p, r).max()) for _, p, r in curves)
    print(f"\ndense grid {region}: max err {worst:.2e} over {len(freqs)} frequencies, none excluded")
    assert worst < RECEPTANCE_TOL


# --------------------------------------------------------------------------------------
# (c) the other support types
# --------------------------------------------------------------------------------------
CONTINUOUS = BASE.with_changes({"support.type": "continuous_slab"})              # cell 6.5 m
CONTINUOUS_ONE_BAY = BASE.with_changes({"support.type": "continuous_slab",       # cell 0.65 m
                                        "fastener.per_slab": 1})
SLEEPERS = BASE.with_changes({"support.type": "sleepers"})


@pytest.mark.parametrize("product_spec,label", [(CONTINUOUS, "cell 10 bays"),
                                                (CONTINUOUS_ONE_BAY, "cell 1 bay")])
def test_continuous_slab(product_spec, label):
    """The same physical track (continuous slab, fasteners every 0.65 m from 0.3 m) described
    with a 10-bay and a 1-bay cell, both against the same FE track."""
    curves = []
    for x in (X_FASTENER, X_MIDSPAN):
        c = _case(CONTINUOUS, N_CELLS_CONTINUOUS, x, (x,), (x,), product_spec=product_spec)
        curves += [(f"rail, x = {x:g} m", c["rail"][:, 0], c["fe_rail"][:, 0], c["check_rail"][:, 0]),
                   (f"slab, x = {x:g} m", c["slab"][:, 0], c["fe_slab"][:, 0], c["check_slab"][:, 0])]
    plot = "continuous_slab.png" if product_spec is CONTINUOUS else None
    _check_curves(f"continuous slab ({label})", FREQS, curves, plot=plot,
                  title="Continuous slab: point receptances over a fastener and at mid-span "
                        "(slab under the load)")


def test_sleepers():
    curves = []
    for x, xs in ((X_FASTENER, X_FASTENER), (X_MIDSPAN, X_FASTENER)):
        c = _case(SLEEPERS, N_CELLS, x, (x,), (xs,))
        curves += [(f"rail, x = {x:g} m", c["rail"][:, 0], c["fe_rail"][:, 0], c["check_rail"][:, 0]),
                   (f"sleeper {xs:g} m, load {x:g} m", c["slab"][:, 0], c["fe_slab"][:, 0],
                    c["check_slab"][:, 0])]
    _check_curves("sleepers", FREQS, curves, plot="sleepers.png",
                  title="Sleeper track: point receptances over a fastener and at mid-span "
                        "(sleeper displacement)")


# --------------------------------------------------------------------------------------
# (d) moving harmonic load: time-stepped FE vs the product
# --------------------------------------------------------------------------------------
MOVING_SPEED = 50.0                        # m/s
PAD_LOSS_EQ, LAYER_LOSS_EQ = 0.25, 0.2     # equivalent loss factors w c / k at the load frequency
BALLAST_LOSS_EQ = 1.0                      # sleepers: the default ballast loss factor
MOVING_POSITIONS = np.unique(np.round(np.r_[
    np.arange(0.0, L, 0.25),                                   # every 0.25 m
    [BASE.fastener_positions[0], 0.625, X_FASTENER, X_MIDSPAN,  # over / between fasteners
     X_END_FASTENER, 6.3, 6.4, SLAB_LENGTH, X_END_BAY, 6.49]], 9))  # slab end and the gap


def viscous_spec(freq, support="separate_slabs"):
    """The default track (with support.type = support) with every loss factor 0 and
    dashpots giving the equivalent loss factors PAD_LOSS_EQ (fasteners), LAYER_LOSS_EQ
    (elastic layer) and BALLAST_LOSS_EQ (sleepers) at freq: the FE time domain accepts
    viscous damping only, and the product takes the same dashpot parameters."""
    w = 2.0 * math.pi * freq
    return BASE.with_changes({
        "support.type": support,
        "rail.loss_factor": 0.0, "slab.loss_factor": 0.0,
        "fastener.loss_factor": 0.0, "support.loss_factor": 0.0,
        "sleeper.ballast_loss_factor": 0.0,
        "fastener.dashpot": PAD_LOSS_EQ * BASE["fastener.stiffness"] / w,
        "support.dashpot_per_length": LAYER_LOSS_EQ * BASE["support.stiffness_per_length"] / w,
        "sleeper.ballast_dashpot": BALLAST_LOSS_EQ * BASE["sleeper.ballast_stiffness"] / w,
    })


def _moving_case(spec, freq, label, plot):
    tr = Track(spec)
    fe = FETrack(spec.to_dict(), n_cells=N_CELLS)
    fe_rail, fe_slab, info = fe.moving_load_envelope(MOVING_SPEED, freq, MOVING_POSITIONS,
                                                     return_info=True)
    m = tr.moving_load(MOVING_SPEED, freq, MOVING_POSITIONS)
    if plot:
        fine = np.linspace(0.0, L, 521)[:-1]
        mf = tr.moving_load(MOVING_SPEED, freq, fine)
        gap = SLAB_LENGTH if spec.support_type == "separate_slabs" else None
        moving_load_plot(plot, f"{label}: moving harmonic load {freq:g} Hz at {MOVING_SPEED:g} m/s, "
                               f"viscous damping (eta_eq pad {PAD_LOSS_EQ}, layer {LAYER_LOSS_EQ})",
                         fine, mf.rail, mf.slab, MOVING_POSITIONS, fe_rail, fe_slab, L,
                         tr.fastener_positions, gap)
    spread = float(np.max(np.abs(info["rail_per_cell"] - fe_rail)) / np.max(np.abs(fe_rail)))
    err_rail = _rel(m.rail, fe_rail)
    has_slab = ~np.isnan(fe_slab)     # the FE has no slab (sleeper) under a load over a gap
    err_slab = np.abs(m.slab[has_slab] - fe_slab[has_slab]) / np.max(np.abs(fe_slab[has_slab]))
    print(f"\n{label}, moving load {freq:g} Hz: rail max err {err_rail.max():.2e} at "
          f"{MOVING_POSITIONS[np.argmax(err_rail)]:g} m; slab max err (rel. to max) "
          f"{err_slab.max():.2e} at {MOVING_POSITIONS[has_slab][np.argmax(err_slab)]:g} m; "
          f"{has_slab.sum()} of {len(MOVING_POSITIONS)} slab points; FE spread {spread:.1e}, "
          f"{info['n_steps']} steps, {info['wall_time']:.1f} s")
    assert spread < MOVING_SPREAD_TOL, spread
    assert err_rail.max() < MOVING_TOL
    assert err_slab.max() < MOVING_TOL


@pytest.mark.slow
@pytest.mark.parametrize("freq", [200.0, 500.0])
def test_moving_load_envelope(freq):
    """Default track: rail at the load and slab under it, over a cell (fasteners, mid-span,
    slab end, joint gap)."""
    _moving_case(viscous_spec(freq), freq, "Default track", f"moving_load_{freq:.0f}Hz.png")


@pytest.mark.slow
@pytest.mark.parametrize("support", ["continuous_slab", "sleepers"])
def test_moving_load_envelope_other_supports(support):
    _moving_case(viscous_spec(500.0, support), 500.0, support.replace("_", " ").capitalize(),
                 f"moving_load_500Hz_{support}.png")
