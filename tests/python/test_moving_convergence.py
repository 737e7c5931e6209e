"""Convergence of the moving-load wavenumber integral in its cut-off B.

Over a fastener the fastener-force terms of the Timoshenko envelope decay only like C/b^2, so a
cut-off B leaves an O(1/B) error (THEORY.md, "Moving harmonic load"). The core counts its last
octave [B/2, B] twice, which equals the missing tail C/B; the error then falls like 1/B^2. This
test measures both behaviours at v = 0, where the exact answer is the stationary receptance, and
writes docs/validation/moving_load_convergence.png.
"""
import numpy as np
import pytest

import validation_plots as vp
from slabtrack import Track

OCTAVES = np.arange(0, 7)
B_FINE = 20.0
DB = 0.005  # fine enough that the step error (< 1e-7) does not hide the cut-off error
# Without the correction the fastener error must halve per octave (1/B) within 20 %.
HALVING = (0.4, 0.6)
# With it, at the default B = 320 rad/m (4 octaves) the error is below 5e-5 and at least 10x
# smaller than without (measured: 4e-6 vs 2.7e-4 at 300 Hz and 2 kHz).
CORRECTED_TOL = 5e-5
GAIN = 10.0


@pytest.mark.parametrize("freq", [300.0, 2000.0])
def test_cutoff_convergence_over_a_fastener(freq):
    t = Track.default()
    m = t._model
    ps = np.array([3.55, 3.225])  # over a fastener, mid-span
    exact = np.array([m.rail_receptance(p, np.array([p]), np.array([freq]), 1e-12)[0, 0] for p in ps])
    err = {}
    for corr in (True, False):
        e = []
        for oc in OCTAVES:
            rail = m.moving_load(0.0, freq, ps, 0, DB, B_FINE, int(oc), 2.0, corr)[0]
            e.append(np.abs(rail / exact - 1))
        err[corr] = np.array(e)  # (octaves, positions)
    B = B_FINE * 2.0**OCTAVES
    vp.moving_convergence(B, {
        f"{freq:g} Hz, over a fastener, with tail correction": err[True][:, 0],
        f"{freq:g} Hz, over a fastener, without": err[False][:, 0],
        f"{freq:g} Hz, mid-span, with tail correction": err[True][:, 1],
        f"{freq:g} Hz, mid-span, without": err[False][:, 1],
    }, path=f"moving_load_convergence_{freq:g}Hz.png")
    ratios = err[False][2:, 0] / err[False][1:-1, 0]
    assert np.all((ratios > HALVING[0]) & (ratios < HALVING[1])), ratios
    assert err[True][4, 0] < CORRECTED_TOL
    assert err[True][4, 0] * GAIN < err[False][4, 0]
