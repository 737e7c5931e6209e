"""EN 15461 track decay rate: the product's Track.decay_rate against an independent
computation from the finite-element reference model (tests/python/fe_track.py).

The reference takes FE transfer receptances of the rail (and of the slab) at the 29 EN 15461
positions x_ref + m * d (m = 0, 0.25, ..., 66 bays, d = mean fastener spacing; PHYSICS_NOTES
5.1), averages |A|^2 over 9 log-spaced frequencies per one-third-octave band (the midpoints
of 9 equal log intervals between the exact base-10 band edges f_m 10^(+-1/20), as the
core's TrackModel::decay_rate does) and applies EN 15461 Formula 1,

    DR = 4.343 / sum_n (|A(x_n)|^2 / |A(x_0)|^2) dx_n,
    dx_0 = (x_1 - x_0)/2,  dx_n = (x_{n+1} - x_{n-1})/2,  dx_last = x_last - x_{last-1},

written here again (en15461_decay) and checked on a pure exponential against its exact sum.
Report: docs/validation.md; plot: docs/validation/decay_rate.png.

Run: cd /work/main && PYTHONPATH=python_harness .venv/bin/python -m pytest \
     tests/python/test_decay_validation.py -q
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from fe_track import FETrack
from slabtrack import Track
from validation_plots import decay_plot

# --------------------------------------------------------------------------------------
# tolerances (relative)
# --------------------------------------------------------------------------------------
# product vs FE decay rate. Both use the same positions, band sampling and formula, so
# only the receptances differ: the FE's are converged to ~1e-5 in track length (51 cells)
# and to ~5e-4 in mesh at 5 kHz (measured effect on DR: <= 5.3e-4). 1 % keeps a 20x margin
# and is far below anything that matters for a decay rate (EN 15461 quotes 0.1 dB/m
# resolution; a few percent would already be acceptable physically).
DECAY_TOL = 0.01
# product decay_rate vs Formula 1 applied to the product's own receptances at the same
# frequencies: identical inputs, only the Brillouin-zone quadrature (rel_tol 1e-9) differs.
SAME_INPUT_TOL = 1e-6
# Formula 1 on an exponential vs its exact closed-form sum: round-off only.
FORMULA_TOL = 1e-12

# --------------------------------------------------------------------------------------
# EN 15461 (PHYSICS_NOTES 5.1), written independently of the product
# --------------------------------------------------------------------------------------
EN_DISTANCES_BAYS = np.array([0, 0.25, 0.5, 0.75, 1, 1.25, 1.5, 1.75, 2, 2.25, 2.5, 3, 3.5, 4,
                              5, 6, 7, 8, 10, 12, 16, 20, 24, 30, 36, 42, 48, 54, 66], float)
POINTS_PER_BAND = 9
NOMINAL_BANDS = np.array([100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250, 1600,
                          2000, 2500, 3150, 4000, 5000], float)


def en15461_decay(x, a2):
    """EN 15461 Formula 1 (dB/m) for band energies a2 (|A|^2) at distances x (m, x[0] = 0)."""
    x, a2 = np.asarray(x, float), np.asarray(a2, float)
    dx = np.empty_like(x)
    dx[0] = 0.5 * (x[1] - x[0])
    dx[1:-1] = 0.5 * (x[2:] - x[:-2])
    dx[-1] = x[-1] - x[-2]
    return 4.343 / np.sum(a2 / a2[0] * dx)


def band_sample_frequencies(nominal):
    """The 9 frequencies (Hz) of one band: midpoints of 9 equal log intervals between the
    exact base-10 edges of the one-third-octave band of the nominal centre."""
    n = round(10.0 * math.log10(nominal / 1000.0))
    centre = 1000.0 * 10.0 ** (n / 10.0)
    return centre, centre * 10.0 ** (-0.05 + 0.1 * (np.arange(POINTS_PER_BAND) + 0.5)
                                     / POINTS_PER_BAND)


def exponential_sum_exact(g, x):
    """Exact value of sum_n exp(-2 g x_n) dx_n on the grid x (runs of uniform spacing):
    on a run of spacing h from a to b the weights are the trapezoidal rule, whose sum for
    exp(-2 g x) is (h/2) coth(g h) (exp(-2 g a) - exp(-2 g b)); the last point carries an
    extra half interval (h_last/2) exp(-2 g x_last)."""
    x = np.asarray(x, float)
    h = np.diff(x)
    total = 0.0
    start = 0
    for i in range(1, len(h) + 1):                      # split into runs of equal spacing
        if i == len(h) or not math.isclose(h[i], h[start], rel_tol=1e-12):
            a, b, hh = x[start], x[i], h[start]
            total += 0.5 * hh / math.tanh(g * hh) * (math.exp(-2 * g * a) - math.exp(-2 * g * b))
            start = i
    return total + 0.5 * h[-1] * math.exp(-2 * g * x[-1])


# --------------------------------------------------------------------------------------
# the formula itself
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("g", [0.01, 0.05, 0.2, 1.0, 3.0])
def test_formula_on_a_pure_exponential(g):
    """A(x) = exp(-g x): DR = 8.686 g for a continuous, infinite record. On the EN grid the
    sum is exactly exponential_sum_exact: the truncation at x_max = 66 bays gives the factor
    1/(1 - exp(-2 g x_max)) and the coarse far grid the trapezoidal factor g h coth(g h)."""
    d = 0.65
    x = EN_DISTANCES_BAYS * d
    dr = en15461_decay(x, np.exp(-2 * g * x))
    expected = 4.343 / exponential_sum_exact(g, x)
    assert abs(dr / expected - 1) < FORMULA_TOL, (dr, expected)
    # the same number split into its three effects: truncation at x_max, trapezoidal
    # weights on the coarse runs, and the full (not half) interval of the last point
    continuous = 8.686 * g
    truncated = continuous / (1 - math.exp(-2 * g * x[-1]))
    end_extra = 0.5 * (x[-1] - x[-2]) * math.exp(-2 * g * x[-1])
    trapezoid_only = 4.343 / (exponential_sum_exact(g, x) - end_extra)
    print(f"\ng = {g}/m: DR {dr:.6f} dB/m = 8.686 g x {dr / continuous:.6f}; truncation alone "
          f"x {truncated / continuous:.6f}; + trapezoidal runs x {trapezoid_only / continuous:.6f}; "
          f"+ last-point weight x {expected / continuous:.6f}")


def test_band_sampling_matches_the_product_band_table():
    dr = Track.default().decay_rate(bands=NOMINAL_BANDS)
    centres = np.array([band_sample_frequencies(b)[0] for b in NOMINAL_BANDS])
    np.testing.assert_allclose(dr.centres, centres, rtol=1e-12)
    np.testing.assert_array_equal(dr.bands, NOMINAL_BANDS)
    assert dr.floor == pytest.approx(4.343 / (66 * 0.65), rel=1e-3)   # EN 15461 Formula 2


# --------------------------------------------------------------------------------------
# product vs FE
# --------------------------------------------------------------------------------------
N_CELLS = 51        # 331.5 m; 4-cell absorbers (26 m) at each end; the 42.9 m EN span sits in
#                     the middle with > 110 m of track on either side (31 cells: 1.2e-3 in the
#                     1 kHz band from end reflections, 41 cells 4e-4, 51 cells 1e-5; measured)


def _slab_point(x, slab_length, cell):
    """Slab coordinate used for a response point that falls into a joint gap: the nearer
    slab end; at mid-gap the end of the slab on the load side (lower x). This is the
    product's convention (support.cpp SeparateSlabs::response_row); the FE has no slab there."""
    j = math.floor(x / cell)
    s = x - j * cell
    if s <= slab_length:
        return x
    return j * cell + (slab_length if s - slab_length <= cell - s else cell)


@functools.lru_cache(maxsize=None)
def _results():
    track = Track.default()
    spec = track.spec
    L = track.cell_length
    d = L / len(track.fastener_positions)
    prod_rail = track.decay_rate(bands=NOMINAL_BANDS)
    prod_slab = track.decay_rate(bands=NOMINAL_BANDS, which="slab")
    x_ref = prod_rail.x_ref
    x_rel = EN_DISTANCES_BAYS * d
    slab_pts = np.array([_slab_point(x_ref + xi, spec["slab.length"], L) for xi in x_rel])
    fe = FETrack(spec.to_dict(), n_cells=N_CELLS)
    j0 = (N_CELLS - int(math.ceil(x_rel[-1] / L))) // 2
    x0 = j0 * L
    assert x0 + x_ref > fe.absorber_length and x0 + x_ref + x_rel[-1] < fe.length - fe.absorber_length
    fe_rail, fe_slab, same_input = [], [], []
    for nominal in NOMINAL_BANDS:
        _, freqs = band_sample_frequencies(nominal)
        r, s = fe.frequency_response(x0 + x_ref, freqs, x_rail=x0 + x_ref + x_rel,
                                     x_slab=x0 + slab_pts)
        fe_rail.append(en15461_decay(x_rel, np.mean(np.abs(r) ** 2, axis=0)))
        fe_slab.append(en15461_decay(x_rel, np.mean(np.abs(s) ** 2, axis=0)))
        pr = track.rail_receptance(x_ref, x_ref + x_rel, freqs)
        same_input.append(en15461_decay(x_rel, np.mean(np.abs(pr) ** 2, axis=0)))
    fine = np.geomspace(89.0, 5620.0, 200)
    least = track.dispersion(fine).attenuation_db_per_m.min(axis=1)
    return dict(prod_rail=prod_rail, prod_slab=prod_slab, fe_rail=np.array(fe_rail),
                fe_slab=np.array(fe_slab), same_input=np.array(same_input), fine=fine,
                least=least, slab_pts=slab_pts, x_ref=x_ref, x_rel=x_rel)


def _plot(res):
    decay_plot("decay_rate.png",
               f"EN 15461 decay rate, default track, excitation at mid-span x = {res['x_ref']:g} m",
               NOMINAL_BANDS, res["prod_rail"].rate, res["fe_rail"], res["fine"], res["least"],
               floor=res["prod_rail"].floor,
               extra=[("slab", NOMINAL_BANDS, res["prod_slab"].rate, res["fe_slab"])])


def _assert_bands_agree(which, product, fe):
    err = np.abs(product / fe - 1)
    print(f"\n{which} decay rate (dB/m), band: slabtrack / FE / rel. diff\n" + "\n".join(
        f"  {b:6.0f}: {p:.4f} / {f:.4f} / {e:.1e}" for b, p, f, e in zip(NOMINAL_BANDS, product, fe, err)))
    assert err.max() < DECAY_TOL, (NOMINAL_BANDS[np.argmax(err)], err.max())


def test_rail_decay_rate_vs_fe():
    res = _results()
    _plot(res)
    _assert_bands_agree("rail", res["prod_rail"].rate, res["fe_rail"])


def test_decay_rate_is_formula_1_of_the_product_receptances():
    """The core's band averaging and Formula 1 (not exposed to Python) reproduce this file's
    en15461_decay applied to the product's own rail receptances."""
    res = _results()
    err = np.abs(res["prod_rail"].rate / res["same_input"] - 1)
    print(f"\ncore decay_rate vs Formula 1 on product receptances: max rel. diff {err.max():.1e}")
    assert err.max() < SAME_INPUT_TOL


def test_slab_decay_rate_vs_fe():
    """Slab response along the track. One EN position (5 bays from the default mid-span
    x_ref = 3.225 m) falls at mid-gap, 6.475 m, where neither model has a slab: both use the
    slab end on the load side (the product's convention)."""
    res = _results()
    _plot(res)
    _assert_bands_agree("slab", res["prod_slab"].rate, res["fe_slab"])
