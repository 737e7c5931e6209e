"""Tests proving the independent FE reference model (fe_track.py) right.

Nothing here uses the product: every reference is a closed form (infinite beams on a
continuous foundation, the Timoshenko pinned-pinned frequency, rigid / modal free-free slab
on a Winkler layer), an internal consistency property (condensed vs full solve,
reciprocity, element matrices against textbook matrices), or a convergence study (mesh,
track length, time step).  Conventions as in fe_track: exp(+i w t), displacement and force
positive downward, SI units.

Run: cd /work/main && /work/venv/bin/python -m pytest tests/python/test_fe_reference.py -q
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from fe_track import FETrack, _Element, _fixed_fixed_deflection, timoshenko_pinned_pinned_frequency

# --------------------------------------------------------------------------------------
# tolerances (relative unless stated)
# --------------------------------------------------------------------------------------
# brief: smeared (closely spaced fasteners) FE rail vs the closed-form infinite beam on a
# continuous foundation within 1 %; measured <= 3e-4 (discreteness + track length), and
# 3e-5 for the continuous-slab (two-beam) case.
SMEARED_TOL = 0.01
# pinned-pinned peak of the mid-span receptance vs the closed-form root: the peak of a
# damped response sits within a fraction of a half-power bandwidth of the undamped bay
# mode (eta = 0.02 -> half-power width 1 %); measured 3.4e-4 (Timoshenko), 1.6e-4 (Euler).
PINNED_PINNED_TOL = 2e-3
# rigid slab on a Winkler layer: static 1/(k L) and 4/(k L), heave peak sqrt(k/m); only
# the (huge but finite) slab stiffness separates FE and closed form; measured < 2e-6.
RIGID_SLAB_TOL = 1e-4
# flexible free-free slab vs its modal sum (150 elastic modes + 2 rigid-body modes);
# measured difference 1e-4 (max over 5 points, 0-1 kHz, relative to the largest value).
SLAB_MODAL_TOL = 1e-3
# brief: time-stepped moving load at small speed vs the stationary receptance within 2 %;
# measured 1e-3 at 1 m/s, 200 Hz; at 500 Hz the slab needs the v -> 0 extrapolation (below).
# The remaining difference is the true moving-load effect (linear in speed).
MOVING_SLOW_TOL = 0.02
# brief: halving the element size changes the 5 kHz receptance by less than 0.5 %;
# measured 3e-4 with the default rail p=4 elements, 4 per bay (the two-node element would
# need far more than 32 per bay).
MESH_TOL = 0.005
# end reflections: default 31-cell track with absorbing ends vs a 121-cell track without;
# brief asks for the 2 % level, measured 1.5e-3 (rail) for the default track.
END_REFLECTION_TOL = 0.005
# time step: default 64 steps per period (pre-warped) vs 128, 50 m/s, 500 Hz; measured
# rail 5e-4, slab (relative to its maximum over the cell) 6e-3 -- the slab under the load is
# the most dt-sensitive output (lightly damped slab modes, Doppler-shifted side components).
DT_TOL_RAIL = 1e-3
DT_TOL_SLAB = 1e-2
# exact algebra (condensation, reciprocity, element matrices): round-off only.
EXACT_TOL = 1e-9

DEFAULT = {   # copy of /work/shared/params/default_track.json (half track, SI)
    "rail": {"E": 205900000000.0, "G": 79200000000.0, "rho": 7850.0, "A": 0.007745,
             "I": 3.217e-05, "kappa": 0.4, "loss_factor": 0.01},
    "fastener": {"stiffness": 60000000.0, "loss_factor": 0.25, "spacing": 0.65,
                 "per_slab": 10, "first_offset": 0.3},
    "slab": {"length": 6.45, "gap": 0.05, "E": 36000000000.0, "rho": 2500.0,
             "width_half": 1.275, "thickness": 0.2, "loss_factor": 0.02},
    "support": {"stiffness_per_length": 1200000000.0, "loss_factor": 0.2},
    "load": {"speed": 83.33},
}


def params(**changes):
    """Deep copy of DEFAULT with {"block.key": value} changes ("block": dict replaces)."""
    p = copy.deepcopy(DEFAULT)
    for k, v in changes.items():
        if "." in k:
            b, key = k.split(".")
            p.setdefault(b, {})[key] = v
        else:
            p[k] = v
    return p


def viscous_params(f_ref):
    """Default track with the pad and layer loss factors replaced by dashpots giving
    eta_equivalent = w c / k = 0.25 at f_ref; rail and slab loss factors zero."""
    w = 2 * np.pi * f_ref
    p = copy.deepcopy(DEFAULT)
    p["rail"]["loss_factor"] = 0.0
    p["slab"]["loss_factor"] = 0.0
    p["fastener"].update(loss_factor=0.0, dashpot=0.25 * p["fastener"]["stiffness"] / w)
    p["support"].update(loss_factor=0.0, dashpot_per_length=0.25 * p["support"]["stiffness_per_length"] / w)
    return p


def rel(a, b):
    return np.max(np.abs(np.asarray(a) / np.asarray(b) - 1.0))


# --------------------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------------------
def _k_fourth_quadrant(k4):
    """Root k of k^4 = k4 with -pi/2 < arg k <= 0."""
    roots = complex(k4) ** 0.25 * np.exp(0.5j * np.pi * np.arange(4))
    sel = [q for q in roots if -np.pi / 2 < np.angle(q) <= 1e-12]
    return sel[0]


def euler_winkler_point(EI, m, s, w):
    """Infinite Euler beam on a Winkler layer s (complex, per length): alpha(0) =
    -(1+i)/(4 EI k^3), k^4 = (m w^2 - s)/EI (THEORY / NOTES 3.1)."""
    k = _k_fourth_quadrant((m * w * w - s) / EI)
    return -(1 + 1j) / (4 * EI * k ** 3)


def timoshenko_winkler_point(EI, kGA, m, rI, s, w):
    """Infinite Timoshenko beam on a Winkler layer: g(0) = A1 + A2 (NOTES 1.4)."""
    a = EI * kGA
    b = EI * (s - m * w * w) - kGA * rI * w * w
    c = (s - m * w * w) * (kGA - rI * w * w)
    disc = np.sqrt(b * b - 4 * a * c + 0j)
    r1, r2 = (-b + disc) / (2 * a), (-b - disc) / (2 * a)

    def q(r):
        qq = np.sqrt(r + 0j)
        return qq if qq.imag < 0 else -qq

    def N(r):
        return EI * r + kGA - rI * w * w

    return N(r1) / (2j * q(r1) * a * (r1 - r2)) - N(r2) / (2j * q(r2) * a * (r1 - r2))


def euler_two_beam_point(EI_r, m_r, s_p, EI_s, m_s, s_b, w):
    """Infinite Euler rail on a continuous pad layer s_p on an infinite Euler slab beam on a
    Winkler layer s_b.  Rail receptance = (1/2pi) int D_s/(D_r D_s - s_p^2) db with
    D_r = EI_r u + s_p - m_r w^2, D_s = EI_s u + s_p + s_b - m_s w^2, u = b^4; partial
    fractions in u and (1/2pi) int db/(b^4 - u_j) = -(1+i)/(4 k_j^3), k_j^4 = u_j."""
    A = s_p - m_r * w * w
    B = s_p + s_b - m_s * w * w
    # (EI_r u + A)(EI_s u + B) - s_p^2 = EI_r EI_s (u - u1)(u - u2)
    qa, qb, qc = EI_r * EI_s, EI_r * B + EI_s * A, A * B - s_p ** 2
    disc = np.sqrt(qb * qb - 4 * qa * qc + 0j)
    u1, u2 = (-qb + disc) / (2 * qa), (-qb - disc) / (2 * qa)
    R1 = (EI_s * u1 + B) / (qa * (u1 - u2))
    R2 = (EI_s * u2 + B) / (qa * (u2 - u1))
    return sum(R * (-(1 + 1j) / (4 * _k_fourth_quadrant(u) ** 3)) for R, u in ((R1, u1), (R2, u2)))


@functools.lru_cache(maxsize=None)
def _free_free_root(j):
    """j-th positive root of cos z cosh z = 1 (4.7300, 7.8532, ...)."""
    z0 = (j + 1.5) * math.pi
    return brentq(lambda z: math.cos(z) - 1.0 / math.cosh(z), z0 - 0.5, z0 + 0.5, xtol=1e-14)


@functools.lru_cache(maxsize=None)
def _gauss(n):
    return np.polynomial.legendre.leggauss(n)


def free_free_modal_receptance(x, x0, f, L, EI, m, k, n_elastic=150):
    """Receptance of a free-free Euler beam (length L, complex EI, mass/length m) on a
    Winkler layer k (complex, per length): modal sum over heave, pitch and n_elastic
    bending modes (NOTES 1.7), shapes normalised to int phi^2 = L numerically."""
    w = 2 * np.pi * f
    x = np.atleast_1d(np.asarray(x, float))

    root = _free_free_root

    def shape(lam, y):
        X = lam * L
        z = lam * y
        e = math.exp(-X)
        # 1 - sigma and the growing part evaluated stably
        den = 0.5 * (1 - e * e) - math.sin(X) * e
        one_m_sigma_scaled = (math.cos(X) - math.sin(X) - e) / den      # (1 - sigma) e^X
        sigma = 1.0 - one_m_sigma_scaled * e
        return (np.cos(z) - sigma * np.sin(z)
                + 0.5 * (one_m_sigma_scaled * np.exp(z - X) + (1 + sigma) * np.exp(-z)))

    yq, wq = _gauss(400)
    yq = 0.5 * L * (yq + 1)
    wq = 0.5 * L * wq
    total = np.zeros(len(x), complex)
    modes = [(lambda y: np.ones_like(y), 0.0), (lambda y: math.sqrt(3) * (2 * y / L - 1), 0.0)]
    for j in range(n_elastic):
        lam = root(j) / L
        modes.append(((lambda y, lam=lam: shape(lam, y)), lam))
    for phi, lam in modes:
        norm = np.sum(wq * phi(yq) ** 2) / L
        wn2 = (EI * lam ** 4 + k) / m
        total += phi(x) * phi(np.array([x0]))[0] / (norm * m * L * (wn2 - w * w))
    return total


# --------------------------------------------------------------------------------------
# element and solver consistency
# --------------------------------------------------------------------------------------
def test_element_matrices_against_textbook():
    r = DEFAULT["rail"]
    EI, kGA = r["E"] * r["I"], r["kappa"] * r["G"] * r["A"]
    l = 0.13
    phi = 12 * EI / (kGA * l * l)
    K_timo = EI / ((1 + phi) * l ** 3) * np.array(
        [[12, 6 * l, -12, 6 * l], [6 * l, (4 + phi) * l * l, -6 * l, (2 - phi) * l * l],
         [-12, -6 * l, 12, -6 * l], [6 * l, (2 - phi) * l * l, -6 * l, (4 + phi) * l * l]])
    iie = _Element(l, EI, kGA, 1.0, 1.0, False, None)
    assert np.max(np.abs(iie.K - K_timo)) / np.max(np.abs(K_timo)) < EXACT_TOL
    K_herm = EI / l ** 3 * np.array([[12, 6 * l, -12, 6 * l], [6 * l, 4 * l * l, -6 * l, 2 * l * l],
                                     [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    M_herm = l / 420 * np.array([[156, 22 * l, 54, -13 * l], [22 * l, 4 * l * l, 13 * l, -3 * l * l],
                                 [54, 13 * l, 156, -22 * l], [-13 * l, -3 * l * l, -22 * l, 4 * l * l]])
    herm = _Element(l, EI, kGA, 1.0, 0.0, True, None)
    assert np.max(np.abs(herm.K - K_herm)) / np.max(np.abs(K_herm)) < EXACT_TOL
    assert np.max(np.abs(herm.M - M_herm)) / np.max(np.abs(M_herm)) < EXACT_TOL
    # p-elements contain the exact static solutions: condensing the bubbles statically
    # gives the exact static stiffness (= the exact-static-shape element / Hermite element)
    for euler, ref, order in ((False, K_timo, 4), (False, K_timo, 5), (True, K_herm, 5)):
        e = _Element(l, EI, kGA, 1.0, 1.0, euler, order)
        Kc = e.K[:4, :4] - e.K[:4, 4:] @ np.linalg.solve(e.K[4:, 4:], e.K[4:, :4])
        assert np.max(np.abs(Kc - ref)) / np.max(np.abs(ref)) < EXACT_TOL
    # clamped-clamped Timoshenko beam, central unit load: l^3/(192 EI) + l/(4 kGA)
    assert abs(_fixed_fixed_deflection(l, l / 2, EI, kGA, False)
               / (l ** 3 / (192 * EI) + l / (4 * kGA)) - 1) < EXACT_TOL


@pytest.mark.parametrize("support", ["separate_slabs", "continuous_slab", "sleepers"])
def test_condensed_solve_equals_full_solve_and_reciprocity(support):
    p = params(**{"support.type": support, "fastener.dashpot": 2e4, "support.dashpot_per_length": 1e5,
                  "sleeper": {"mass": 150.0, "ballast_stiffness": 1e8, "ballast_loss_factor": 0.5,
                              "ballast_dashpot": 1e4}})
    tr = FETrack(p, n_cells=9)
    L = tr.cell_length
    x1, x2 = 4 * L + 0.3 + 2 * 0.65, 4 * L + 0.3 + 5.5 * 0.65
    f = [0.0, 37.0, 410.0, 2900.0]
    a = tr.frequency_response(x1, f, x_rail=[x1, x2], x_slab=[x1])
    b = tr.frequency_response(x1, f, x_rail=[x1, x2], x_slab=[x1], solver="full")
    assert rel(a[0], b[0]) < EXACT_TOL and rel(a[1], b[1]) < EXACT_TOL
    c = tr.frequency_response(x2, f, x_rail=[x1])
    assert rel(c[0][:, 0], a[0][:, 1]) < EXACT_TOL                 # H(x2 <- x1) = H(x1 <- x2)
    d = tr.support_frequency_response(x1, f, x_rail=[x1])
    assert rel(d[0][:, 0], a[1][:, 0]) < EXACT_TOL                 # rail <- slab = slab <- rail


def test_static_receptance_is_real_positive_and_negative_frequency_is_conjugate():
    tr = FETrack(DEFAULT, n_cells=9)
    x = 4 * tr.cell_length + 0.3 + 4 * 0.65
    r, s = tr.frequency_response(x, [0.0, 300.0, -300.0], x_rail=[x], x_slab=[x])
    assert r[0, 0].real > 0 and abs(r[0, 0].imag) < EXACT_TOL * abs(r[0, 0])
    assert abs(r[2, 0] - np.conj(r[1, 0])) < EXACT_TOL * abs(r[1, 0])
    assert r[1, 0].imag < 0                                         # damping: response lags


# --------------------------------------------------------------------------------------
# 1. smeared supports vs the closed-form infinite beam on a continuous foundation
# --------------------------------------------------------------------------------------
SMEAR_D = 0.05                      # fastener spacing (m) of the smeared track
SMEAR_FREQS = [50.0, 200.0, 500.0, 1000.0, 2000.0]


def smeared_params(model, eta_r=0.1, support=None):
    """Fasteners every SMEAR_D m with stiffness 60 MN/m * SMEAR_D/0.65 (same stiffness per
    length as the default track); rail loss factor eta_r (so that the ends do not matter)."""
    n = int(round(0.65 / SMEAR_D))
    p = params(**{"rail.model": model, "rail.loss_factor": eta_r})
    p["fastener"].update(stiffness=60e6 * SMEAR_D / 0.65, spacing=SMEAR_D, per_slab=n,
                         first_offset=SMEAR_D / 2)
    if support is None:             # very stiff, massless point supports under the pads
        p["support"] = {"type": "sleepers"}
        p["sleeper"] = {"mass": 0.0, "ballast_stiffness": 1e14, "ballast_loss_factor": 0.0,
                        "ballast_dashpot": 0.0}
    else:
        p["support"] = dict(p["support"], type=support)
    return p


@pytest.mark.parametrize("model", ["euler", "timoshenko"])
def test_smeared_rail_on_stiff_support_vs_infinite_beam_on_winkler(model):
    p = smeared_params(model)
    r = p["rail"]
    eta = r["loss_factor"]
    EI = r["E"] * r["I"] * (1 + 1j * eta)
    kGA = r["kappa"] * r["G"] * r["A"] * (1 + 1j * eta)
    m, rI = r["rho"] * r["A"], r["rho"] * r["I"]
    s = 60e6 / 0.65 * (1 + 1j * p["fastener"]["loss_factor"])
    n_cells = 140
    tr = FETrack(p, n_cells=n_cells, rail_elements_per_span=1)
    x0 = (n_cells // 2) * tr.cell_length + 6.5 * SMEAR_D           # over a fastener
    for x in (x0, x0 + SMEAR_D / 2):                                # ... and between two
        fe = tr.frequency_response(x, SMEAR_FREQS, x_rail=[x])[0][:, 0]
        ref = [euler_winkler_point(EI, m, s, 2 * np.pi * f) if model == "euler"
               else timoshenko_winkler_point(EI, kGA, m, rI, s, 2 * np.pi * f) for f in SMEAR_FREQS]
        assert rel(fe, ref) < SMEARED_TOL, (model, x, np.abs(fe / np.array(ref) - 1))


def test_smeared_rail_on_continuous_slab_vs_infinite_two_beam_track():
    """Continuous slab support: Euler rail on smeared pads on the Euler slab beam on its
    Winkler layer, against the exact infinite two-beam solution."""
    p = smeared_params("euler", eta_r=0.1, support="continuous_slab")
    r, sl, su = p["rail"], p["slab"], p["support"]
    EI_r = r["E"] * r["I"] * (1 + 1j * r["loss_factor"])
    m_r = r["rho"] * r["A"]
    s_p = 60e6 / 0.65 * (1 + 1j * p["fastener"]["loss_factor"])
    EI_s = sl["E"] * sl["width_half"] * sl["thickness"] ** 3 / 12 * (1 + 1j * sl["loss_factor"])
    m_s = sl["rho"] * sl["width_half"] * sl["thickness"]
    s_b = su["stiffness_per_length"] * (1 + 1j * su["loss_factor"])
    n_cells = 140
    tr = FETrack(p, n_cells=n_cells, rail_elements_per_span=1)
    x0 = (n_cells // 2) * tr.cell_length + 6.5 * SMEAR_D
    freqs = [20.0, 150.0, 250.0, 500.0, 1000.0, 2000.0]
    fe = tr.frequency_response(x0, freqs, x_rail=[x0])[0][:, 0]
    ref = [euler_two_beam_point(EI_r, m_r, s_p, EI_s, m_s, s_b, 2 * np.pi * f) for f in freqs]
    assert rel(fe, ref) < SMEARED_TOL, np.abs(fe / np.array(ref) - 1)


# --------------------------------------------------------------------------------------
# 2. Timoshenko pinned-pinned frequency
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["timoshenko", "euler"])
def test_pinned_pinned_peak_of_midspan_receptance(model):
    """Rail on stiff discrete supports (stiff pads on massless rigid blocks); all stiffness
    with the same loss factor 0.02, so the bay mode peaks at its undamped frequency."""
    eta = 0.02
    p = params(**{"rail.model": model, "rail.loss_factor": eta, "fastener.stiffness": 1e10,
                  "fastener.loss_factor": eta, "support": {"type": "sleepers"},
                  "sleeper": {"mass": 0.0, "ballast_stiffness": 1e14, "ballast_loss_factor": eta}})
    r = p["rail"]
    d = p["fastener"]["spacing"]
    if model == "euler":
        f_pp = math.pi / (2 * d * d) * math.sqrt(r["E"] * r["I"] / (r["rho"] * r["A"]))
    else:
        f_pp = timoshenko_pinned_pinned_frequency(r, d)                # ~944 Hz
    tr = FETrack(p, n_cells=21)
    x_mid = 10 * tr.cell_length + 0.3 + 4.5 * d

    def neg_abs(f):
        return -abs(tr.frequency_response(x_mid, [f], x_rail=[x_mid])[0][0, 0])

    res = minimize_scalar(neg_abs, bounds=(0.9 * f_pp, 1.1 * f_pp), method="bounded",
                          options={"xatol": 1e-3})
    assert abs(res.x / f_pp - 1) < PINNED_PINNED_TOL, (res.x, f_pp)


def test_pinned_pinned_closed_form_value():
    # NOTES 3.2 quotes ~945 Hz for CHN60 with E = 2.06e11 (our E = 2.059e11) and kappa = 0.4
    assert abs(timoshenko_pinned_pinned_frequency(DEFAULT["rail"], 0.65) - 944.0) < 2.0


# --------------------------------------------------------------------------------------
# 3. a single free-free slab on its layer
# --------------------------------------------------------------------------------------
def slab_alone(E_factor=1.0, eta_s=0.02, eta_w=0.2):
    """One cell, fasteners with zero stiffness: the slab is not coupled to the rail."""
    p = params(**{"fastener.stiffness": 0.0, "fastener.loss_factor": 0.0,
                  "slab.loss_factor": eta_s, "support.loss_factor": eta_w})
    p["slab"]["E"] *= E_factor
    return p, FETrack(p, n_cells=1)


def test_rigid_slab_static_and_heave_resonance():
    eta_w = 0.05
    p, tr = slab_alone(E_factor=1e8, eta_s=0.0, eta_w=eta_w)       # practically rigid slab
    Ls = p["slab"]["length"]
    k = p["support"]["stiffness_per_length"]
    m = p["slab"]["rho"] * p["slab"]["width_half"] * p["slab"]["thickness"]
    kc = k * (1 + 1j * eta_w)
    # quasi-static (0.01 Hz; exactly 0 Hz is singular because the uncoupled rail floats)
    _, s = tr.support_frequency_response(Ls / 2, [0.01], x_slab=[Ls / 2])
    assert rel(s[0, 0], 1 / (kc * Ls)) < RIGID_SLAB_TOL                   # heave only
    _, s = tr.support_frequency_response(0.0, [0.01], x_slab=[0.0, Ls])
    assert rel(s[0], [4 / (kc * Ls), -2 / (kc * Ls)]) < RIGID_SLAB_TOL    # heave + pitch
    f_heave = math.sqrt(k / m) / (2 * math.pi)                               # ~218 Hz

    def neg_abs(f):
        return -abs(tr.support_frequency_response(Ls / 2, [f], x_slab=[Ls / 2])[1][0, 0])

    res = minimize_scalar(neg_abs, bounds=(0.8 * f_heave, 1.2 * f_heave), method="bounded",
                          options={"xatol": 1e-4})
    assert abs(res.x / f_heave - 1) < RIGID_SLAB_TOL, (res.x, f_heave)
    assert abs(f_heave - 218.4) < 0.5


def test_flexible_slab_vs_modal_sum():
    p, tr = slab_alone()
    sl, su = p["slab"], p["support"]
    Ls = sl["length"]
    EI = sl["E"] * sl["width_half"] * sl["thickness"] ** 3 / 12 * (1 + 1j * sl["loss_factor"])
    m = sl["rho"] * sl["width_half"] * sl["thickness"]
    k = su["stiffness_per_length"] * (1 + 1j * su["loss_factor"])
    xs = [0.0, 0.3, 2.25, 3.225, 6.45]
    for x0 in (0.3, 3.225):
        for f in (0.01, 50.0, 150.0, 218.0, 300.0, 600.0, 1000.0):
            fe = tr.support_frequency_response(x0, [f], x_slab=xs)[1][0]
            ref = free_free_modal_receptance(xs, x0, f, Ls, EI, m, k)
            err = np.max(np.abs(fe - ref)) / np.max(np.abs(ref))
            assert err < SLAB_MODAL_TOL, (x0, f, err)


# --------------------------------------------------------------------------------------
# 4. time-stepped moving load at small speed vs the frequency-domain solve
# --------------------------------------------------------------------------------------
POSITIONS = [2.9, 2.98, 3.1, 3.225]   # over a fastener, inside an element, between, mid-bay
# Both solutions are computed on the same finite track, so a short one would do for the
# comparison itself; but on a short track without absorbers the standing waves near 500 Hz
# (viscous damping only, rail loss 0) are sharp and double the O(v) moving-load deviation,
# so the 500 Hz case uses 17 cells with absorbing ends.


def _slow_case(freq, n_cells):
    tr = FETrack(viscous_params(freq), n_cells=n_cells)
    c = n_cells // 2
    x = c * tr.cell_length + np.array(POSITIONS)
    ref = np.array([tr.frequency_response(xi, [freq], x_rail=[xi], x_slab=[xi]) for xi in x])[:, :, 0, 0]
    return tr, c, ref[:, 0], ref[:, 1]


def test_slow_moving_load_envelope_equals_point_receptance_200Hz():
    tr, c, ref_r, ref_s = _slow_case(200.0, 9)
    rail, slab = tr.moving_load_envelope(1.0, 200.0, POSITIONS, n_avg_cells=1, first_cell=c)
    assert rel(rail, ref_r) < MOVING_SLOW_TOL, np.abs(rail / ref_r - 1)
    assert rel(slab, ref_s) < MOVING_SLOW_TOL, np.abs(slab / ref_s - 1)


@pytest.mark.slow
def test_slow_moving_load_envelope_converges_to_point_receptance_500Hz():
    """At 500 Hz the slab modes are lightly damped (slab loss 0, dashpot layer): the slab
    under a load moving at 1 m/s still differs from the stationary receptance by ~4 %, a real
    moving-load effect that is linear in the speed.  Halving the speed halves it, and the
    linear extrapolation 2*E(v/2) - E(v) to v = 0 meets the receptance."""
    tr, c, ref_r, ref_s = _slow_case(500.0, 17)
    r1, s1 = tr.moving_load_envelope(1.0, 500.0, POSITIONS, n_avg_cells=1, first_cell=c)
    r2, s2 = tr.moving_load_envelope(0.5, 500.0, POSITIONS, n_avg_cells=1, first_cell=c)
    assert rel(r2, ref_r) < MOVING_SLOW_TOL, np.abs(r2 / ref_r - 1)
    dev1, dev2 = np.abs(s1 - ref_s), np.abs(s2 - ref_s)
    k = int(np.argmax(dev1))
    assert 1.8 < dev1[k] / dev2[k] < 2.2                            # O(v) moving-load effect
    assert rel(2 * s2 - s1, ref_s) < MOVING_SLOW_TOL, np.abs((2 * s2 - s1) / ref_s - 1)
    assert rel(2 * r2 - r1, ref_r) < MOVING_SLOW_TOL


def test_time_domain_rejects_loss_factors():
    tr = FETrack(DEFAULT, n_cells=9)
    with pytest.raises(ValueError, match="loss factor"):
        tr.moving_load_envelope(50.0, 200.0, [0.3])


@pytest.mark.slow
def test_moving_load_at_speed_is_steady_and_fast():
    """The brief's performance case (50 m/s, 500 Hz, default 31-cell track, viscous pads and
    layer): under ~60 s, the cell-to-cell spread of the envelope (left-over transients) far
    below the 2 % level."""
    tr = FETrack(viscous_params(500.0))
    pos = np.linspace(0.0, tr.cell_length, 14)[:-1]
    rail, slab, info = tr.moving_load_envelope(50.0, 500.0, pos, return_info=True)
    assert info["wall_time"] < 90.0
    spread = np.max(np.abs(info["rail_per_cell"] - rail)) / np.max(np.abs(rail))
    assert spread < 1e-3, spread


@pytest.mark.slow
def test_time_step_convergence_at_speed():
    tr = FETrack(viscous_params(500.0), n_cells=21)
    pos = np.linspace(0.0, tr.cell_length, 8)[:-1]
    r1, s1 = tr.moving_load_envelope(50.0, 500.0, pos, n_avg_cells=1)
    r2, s2 = tr.moving_load_envelope(50.0, 500.0, pos, n_avg_cells=1, steps_per_period=128)
    assert rel(r1, r2) < DT_TOL_RAIL
    ok = ~np.isnan(s2)
    assert np.max(np.abs(s1[ok] - s2[ok])) / np.max(np.abs(s2[ok])) < DT_TOL_SLAB


# --------------------------------------------------------------------------------------
# 5. mesh convergence at 5 kHz; track length
# --------------------------------------------------------------------------------------
def test_mesh_convergence_at_5kHz():
    freqs = [2600.0, 4000.0, 5000.0]
    out = []
    for ne, hs in ((4, None), (8, 0.65 / 8)):
        tr = FETrack(DEFAULT, n_cells=11, rail_elements_per_span=ne, slab_element_length=hs)
        x = 5 * tr.cell_length + 0.3 + 4 * 0.65
        res = [tr.frequency_response(xl, freqs, x_rail=[xl])[0][:, 0] for xl in (x, x + 0.325, x + 0.1)]
        out.append(np.array(res))
    assert rel(out[0], out[1]) < MESH_TOL, np.abs(out[0] / out[1] - 1)


def test_end_reflections_of_default_track():
    freqs = np.geomspace(100.0, 5000.0, 60)
    res = []
    for n_cells, absorber in ((31, None), (121, 0)):
        tr = FETrack(DEFAULT, n_cells=n_cells, absorber_cells=absorber)
        c = n_cells // 2
        x = c * tr.cell_length + 0.3 + 4 * 0.65
        r, s = tr.frequency_response(x, freqs, x_rail=[x, x + 0.325], x_slab=[x])
        res.append(np.c_[r, s])
    assert rel(res[0], res[1]) < END_REFLECTION_TOL, np.max(np.abs(res[0] / res[1] - 1), axis=0)
