"""The locally reacting (impedance) ground of the 2.5D BEM (slabtrack.bem.ImpedanceGround).

Independent references written here:

* the half-space Green's function as its plane-wave (Sommerfeld / Fourier) integral over the
  horizontal wavenumber ``xi``, by adaptive quadrature on the real ``xi`` axis (scipy ``quad``)::

      G_beta = G(r) + G(r') + (1 / 2 pi i) int_0^inf cos(xi Y) exp(-i gamma Z) (R(gamma) - 1) / gamma dxi

  ``gamma = sqrt(k_e^2 - xi^2)`` (Im <= 0), ``R = (gamma - k beta) / (gamma + k beta)`` with ``k`` the
  3D wavenumber, ``G(r)`` from scipy's ``hankel2`` / ``kv``. The module evaluates the correction on
  a steepest-descent path with a residue for the surface-wave pole instead (docs/bem.md 5b);
* exact fields: a line source inside the body radiating into the half space above the
  impedance plane, ``G_beta(x, x_s)``, is an exact exterior solution; fed with its normal velocity
  the BEM must give it back;
* energy: the power from the surface leaves through a far half circle or is absorbed by the
  ground, ``Re(beta) |p|^2 / (2 rho c)`` per unit area (the admittance acts with ``k``, not ``k_e``).
"""

import math
import os
import pathlib
import subprocess
import sys
import warnings

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy import integrate, special

from slabtrack import ParameterError
from slabtrack import bem
from slabtrack.bem import ImpedanceGround, Section, halfspace_greens_function, tabulate

RHO, C = 1.21, 343.0

# The module's Green's function and its gradient against the spectral integral, relative to
# max(|G_beta|, |grad G_beta| / |k_e|) (and relative to |P| for the correction alone): the brief
# asks for 1e-4; measured at most 2.4e-9 (G), 2.5e-9 (gradient), 5.4e-9 (P) (docs/bem.md 9b).
GREEN_RTOL = 1e-4
# beta = |beta| e^{i pi/4} with |beta| = 1e4 against the pressure-release image G(r) - G(r'): the
# difference is physical, O(1 / (k |beta| r')): measured 5.9e-5 (and 5.9e-3 for |beta| = 100).
PRESSURE_RELEASE_RTOL = 3e-4
# The BEM against exact fields (relative L2 over the active elements weighted by length; the
# receivers plain L2). Measured with CHIEF: circle 7.2e-4 to 9.9e-4 (receivers 8.3e-4 to 1.35e-3),
# open slab 1.4e-3 to 1.9e-3 (receivers 6.4e-4 to 7.4e-4), the same without its two elements at the
# ground (the error sits at the top corners, as on the rigid ground: 1.7e-3 in test_bem.py).
SURFACE_RTOL = 5e-3
RECEIVER_RTOL = 5e-3
# Burton-Miller with constant elements is first order: measured 5.2e-3 (circle, 128 elements) and
# 8.0e-3 (open slab, 70; rigid ground 7.7e-3).
BM_RTOL = 0.02
# Surface power = flux through the half circle + power absorbed by the ground: measured 2.5e-4 and
# 4.0e-4 with the ground taking 51 % and 53 % (evanescent: absorption alone, 1.3e-4); the brief asks
# for about 2e-3. With k_e in place of k in the absorbed power the first balance is off by 10 %.
POWER_BALANCE_RTOL = 2e-3
# The BEM's receiver velocity on the ground against the boundary condition v_n = beta p / (rho c):
# every kernel of the representation formula satisfies it, so it holds to rounding (measured 4e-13).
VELOCITY_RTOL = 1e-9
# Two evaluations of one linear problem that differ only by rounding.
SAME_RTOL = 1e-9
# The brief: a rail-sized section with the impedance ground at most ~10x the rigid solve time;
# measured 3.9-4.1x (168 elements: 0.26-0.28 s against 0.067-0.069 s, CHIEF, single-threaded BLAS).
TIME_RATIO_LIMIT = 10.0


# ----------------------------------------------------------------------------- references


def g0(r, ke):
    ke = complex(ke)
    if ke.imag == 0:
        return -0.25j * special.hankel2(0, ke.real * r)
    return special.kv(0, -ke.imag * r) / (2 * np.pi)


def g0_grad(R, ke):
    """grad of G(|R|) (R (..., 2))."""
    r = np.hypot(R[..., 0], R[..., 1])
    ke = complex(ke)
    if ke.imag == 0:
        d = 0.25j * ke.real * special.hankel2(1, ke.real * r)
    else:
        d = -(-ke.imag) * special.kv(1, -ke.imag * r) / (2 * np.pi)
    return (d / r)[..., None] * R


def cquad(f, a, b, points=None):
    opts = dict(limit=800, epsabs=1e-13, epsrel=1e-11)
    if points is not None:
        opts["points"] = points
    return (integrate.quad(lambda x: np.real(f(x)), a, b, **opts)[0]
            + 1j * integrate.quad(lambda x: np.imag(f(x)), a, b, **opts)[0])


def spectral_correction(Y, Z, ke, kbeta):
    """(P, P_Y, P_Z) of the plane correction by quadrature over real xi (Z > 0)."""
    ke = complex(ke)
    out = np.zeros(3, complex)

    def parts(xi, gam, dxi_over_gamma):
        common = np.exp(-1j * gam * Z) * (-2 * kbeta) / (gam + kbeta) * dxi_over_gamma / (2j * np.pi)
        return (np.cos(xi * Y) * common, -xi * np.sin(xi * Y) * common, -1j * gam * np.cos(xi * Y) * common)

    if ke.imag == 0:
        k = ke.real
        # 0 <= xi <= k_e: xi = k_e cos(u), gamma = k_e sin(u), dxi / gamma = -du (orientation folded in)
        for j in range(3):
            out[j] += cquad(lambda u: parts(k * np.cos(u), k * np.sin(u), 1.0)[j], 0.0, np.pi / 2)
        # xi > k_e: xi = k_e cosh(v), gamma = -i k_e sinh(v), dxi / gamma = i dv
        vmax = np.arccosh(max(45.0 / (k * Z), 1.5)) + 1.0
        vp = np.arcsinh(-1j * kbeta / k).real                      # the surface-wave pole, if near
        pts = [v for v in (vp,) if 0 < v < vmax]
        for j in range(3):
            out[j] += cquad(lambda v: parts(k * np.cosh(v), -1j * k * np.sinh(v), 1j)[j], 0.0, vmax, pts or None)
    else:
        kap = -ke.imag
        # xi = kappa sinh(v), gamma = -i kappa cosh(v), dxi / gamma = i dv
        vmax = np.arcsinh(45.0 / (kap * Z)) + 1.0
        vp = np.arccosh(complex(-1j * kbeta / kap)).real
        pts = [v for v in (vp,) if 0 < v < vmax]
        for j in range(3):
            out[j] += cquad(lambda v: parts(kap * np.sinh(v), -1j * kap * np.cosh(v), 1j)[j], 0.0, vmax, pts or None)
    return out


def ke_of(freq, kx):
    k = 2 * np.pi * freq / C
    return complex(math.sqrt(k * k - kx * kx)) if abs(kx) <= k else complex(0.0, -math.sqrt(kx * kx - k * k))


def rel_l2(x, ref, weights=None):
    w = np.ones(len(ref)) if weights is None else weights
    return float(np.sqrt(np.sum(np.abs(x - ref) ** 2 * w) / np.sum(np.abs(ref) ** 2 * w)))


DB_GRASS = ImpedanceGround.delany_bazley(2e5)      # grass, 200 kPa s/m^2


def quiet(fn, *args, **kw):
    """Delany-Bazley at 500 Hz for grass is below its fitted range (X = 0.003): it warns."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return fn(*args, **kw)


# ----------------------------------------------------------------------------- 1. Green's function

# (frequency Hz, kx / k, ground): propagating at kx = 0 and kx != 0, evanescent.
GREEN_CASES = [
    (500.0, 0.0, ImpedanceGround(0.5 + 0.5j)), (500.0, 0.6, ImpedanceGround(0.5 + 0.5j)),
    (500.0, 1.5, ImpedanceGround(0.5 + 0.5j)), (500.0, 0.0, ImpedanceGround(0.1 - 0.3j)),
    (500.0, 0.6, ImpedanceGround(0.1 - 0.3j)), (500.0, 1.2, ImpedanceGround(0.1 - 0.3j)),
    (500.0, 0.0, DB_GRASS), (500.0, 0.8, DB_GRASS), (500.0, 1.1, DB_GRASS),
    (500.0, 0.0, ImpedanceGround(0.02 + 0.4j)),     # a weakly damped surface wave
    (100.0, 0.5, ImpedanceGround(0.5 + 0.5j)),      # |k_e| r' < 4: the trapezoid rule
]
SOURCE = np.array([0.1, 0.15])
#: The spectral reference on the real xi axis integrates exp(-kappa Z)-sized terms to a result of
#: size exp(-kappa r'): evanescent points with kappa (r' - Z) above this are left out (the module's
#: path has no such cancellation).
SPECTRAL_CANCELLATION = 15.0
FIELD = np.array([[0.3, 0.1], [1.9, 0.05], [-0.6, 0.9], [4.0, 0.02], [0.12, 0.2]])   # Z = z + z0 >= 0.17


@pytest.mark.parametrize("freq,kx_over_k,ground", GREEN_CASES)
def test_green_function_matches_the_spectral_integral(freq, kx_over_k, ground):
    k = 2 * np.pi * freq / C
    ke = ke_of(freq, kx_over_k * k)
    beta = quiet(ground.admittance_at, freq, RHO)
    G, grad = quiet(halfspace_greens_function, FIELD, SOURCE, freq, ke, ground, grad=True)
    for i, x in enumerate(FIELD):
        Y, Z = x[0] - SOURCE[0], x[1] + SOURCE[1]
        if ke.imag != 0 and -ke.imag * (math.hypot(Y, Z) - Z) > SPECTRAL_CANCELLATION:
            continue             # the real-axis integral of a tiny exp(-kappa r') cancels too much
        P, PY, PZ = spectral_correction(Y, Z, ke, k * beta)
        image = SOURCE * [1, -1]
        g_ref = g0(np.hypot(*(x - SOURCE)), ke) + g0(np.hypot(*(x - image)), ke) + P
        grad_ref = g0_grad(x - SOURCE, ke) + g0_grad(x - image, ke) + np.array([PY, PZ])
        scale = max(abs(g_ref), np.max(np.abs(grad_ref)) / abs(ke))
        assert abs(G[i] - g_ref) <= GREEN_RTOL * scale
        assert np.max(np.abs(grad[i] - grad_ref)) <= GREEN_RTOL * abs(ke) * scale
        # the correction alone (it is what the image source does not already give)
        assert abs((G[i] - g_ref)) <= GREEN_RTOL * abs(P)


def test_admittance_acts_with_k_not_ke():
    """In 2.5D the effective 2D admittance is beta k / k_e: a spectral integral with k_e beta in
    the reflection coefficient is a different function, which the module must not reproduce."""
    freq, ground = 500.0, ImpedanceGround(0.5 + 0.5j)
    k = 2 * np.pi * freq / C
    ke = ke_of(freq, 0.6 * k)                              # k_e = 0.8 k
    x = FIELD[0]
    Y, Z = x[0] - SOURCE[0], x[1] + SOURCE[1]
    G = halfspace_greens_function(x[None], SOURCE, freq, ke, ground)[0]
    free = g0(np.hypot(*(x - SOURCE)), ke) + g0(np.hypot(*(x - SOURCE * [1, -1])), ke)
    right = spectral_correction(Y, Z, ke, k * 0.5 * (1 + 1j))[0]
    wrong = spectral_correction(Y, Z, ke, ke.real * 0.5 * (1 + 1j))[0]
    assert abs(G - free - right) <= GREEN_RTOL * abs(right)
    assert abs(G - free - wrong) > 100 * GREEN_RTOL * abs(right)


# ----------------------------------------------------------------------------- 2. limits


def test_zero_admittance_is_the_rigid_ground_to_the_bit():
    freq, kx = 700.0, 3.0
    ke = ke_of(freq, kx)
    g_rigid = halfspace_greens_function(FIELD, SOURCE, freq, ke, "rigid", grad=True)
    g_zero = halfspace_greens_function(FIELD, SOURCE, freq, ke, ImpedanceGround(0.0), grad=True)
    for a, b in zip(g_rigid, g_zero):
        np.testing.assert_array_equal(a, b)
    sec = Section.rectangle(0.6, 0.25, max_element_length=0.03)
    vn = np.cos(np.arange(sec.n_elements) * 0.3) + 0.2j
    rec = np.array([[0.0, 1.0], [2.0, 0.0]])
    for method in ("chief", "burton-miller"):
        a = sec.solve(freq, kx, vn, rec, ground="rigid", method=method)
        b = sec.solve(freq, kx, vn, rec, ground=ImpedanceGround(0j), method=method)
        np.testing.assert_array_equal(a.surface_pressure, b.surface_pressure)
        np.testing.assert_array_equal(a.receiver_pressure, b.receiver_pressure)
        assert b.admittance == 0 and "ImpedanceGround(admittance=0j)" in repr(b)


def test_large_admittance_tends_to_the_pressure_release_image():
    freq = 500.0
    errors = []
    for mag in (1e2, 1e4):
        for kx_over_k in (0.3, 1.4):
            ke = ke_of(freq, kx_over_k * 2 * np.pi * freq / C)
            G = halfspace_greens_function(FIELD, SOURCE, freq, ke, ImpedanceGround(mag * np.exp(0.25j * np.pi)))
            ref = (g0(np.hypot(*(FIELD - SOURCE).T), ke) - g0(np.hypot(*(FIELD - SOURCE * [1, -1]).T), ke))
            errors.append(np.max(np.abs(G - ref)) / np.max(np.abs(ref)))
    assert max(errors[2:]) < PRESSURE_RELEASE_RTOL
    assert max(errors[2:]) < max(errors[:2]) / 30           # converges like 1 / |beta| (measured 100x)


def test_bem_with_large_admittance_gives_the_pressure_release_field():
    freq, kx = 800.0, 4.0
    ke = ke_of(freq, kx)
    sec = Section.circle(0.1, 64, center=(0.0, 0.25))
    src = np.array([0.02, 0.26])
    omega = 2 * np.pi * freq
    R, Ri = sec.midpoints - src, sec.midpoints - src * [1, -1]
    grad = g0_grad(R, ke) - g0_grad(Ri, ke)
    vn = np.sum(grad * sec.normals, axis=1) / (-1j * omega * RHO)
    rec = np.array([[0.0, 1.0], [0.7, 0.1], [-1.5, 0.5]])
    sol = sec.solve(freq, kx, vn, rec, ground=ImpedanceGround(1e6 * (1 + 1j)))
    p_s = g0(np.hypot(*R.T), ke) - g0(np.hypot(*Ri.T), ke)
    p_r = g0(np.hypot(*(rec - src).T), ke) - g0(np.hypot(*(rec - src * [1, -1]).T), ke)
    assert rel_l2(sol.surface_pressure, p_s, sec.lengths) < SURFACE_RTOL
    assert rel_l2(sol.receiver_pressure, p_r) < RECEIVER_RTOL


# ----------------------------------------------------------------------------- 3. exact fields


def exact_field(points, sources, amps, freq, ke, ground):
    p = np.zeros(len(points), complex)
    g = np.zeros((len(points), 2), complex)
    for s, A in zip(sources, amps):
        pp, gg = quiet(halfspace_greens_function, points, s, freq, ke, ground, grad=True)
        p += A * pp
        g += A * gg
    return p, g


def exact_field_problem(sec, sources, amps, freq, kx, ground, rec, method):
    ke = ke_of(freq, kx)
    omega = 2 * np.pi * freq
    active = sec._ground_setup(ground)
    p_s, g_s = exact_field(sec.midpoints[active], sources, amps, freq, ke, ground)
    vn = np.zeros(sec.n_elements, complex)
    vn[active] = np.sum(g_s * sec.normals[active], axis=1) / (-1j * omega * RHO)
    sol = quiet(sec.solve, freq, kx, vn, rec, ground=ground, method=method)
    p_r, _ = exact_field(rec, sources, amps, freq, ke, ground)
    return sol, p_s, p_r


RECEIVERS = np.array([[0.0, 1.0], [0.5, 0.0], [-2.0, 0.0], [1.5, 0.4], [-0.3, 0.15], [0.0, 0.05], [6.0, 1.0]])


@pytest.mark.parametrize("kx_over_k,method,n_el", [(0.4, "chief", 64), (1.3, "chief", 64), (0.4, "burton-miller", 128),
                                                  (0.0, "chief", 64)])
def test_circle_above_the_impedance_ground_reproduces_the_exact_field(kx_over_k, method, n_el):
    freq = 800.0
    k = 2 * np.pi * freq / C
    sec = Section.circle(0.1, n_el, center=(0.0, 0.3))
    ground = ImpedanceGround(0.5 + 0.5j)
    sol, p_s, p_r = exact_field_problem(sec, [(0.03, 0.28)], [1.0], freq, kx_over_k * k, ground, RECEIVERS, method)
    tol = BM_RTOL if method == "burton-miller" else SURFACE_RTOL
    assert rel_l2(sol.surface_pressure, p_s, sec.lengths) < tol
    assert rel_l2(sol.receiver_pressure, p_r) < (BM_RTOL if method == "burton-miller" else RECEIVER_RTOL)
    assert sol.admittance == 0.5 + 0.5j
    # the same data with the rigid ground is a different problem
    rigid = sec.solve(freq, kx_over_k * k, sol.vn, RECEIVERS, ground="rigid", method=method)
    assert rel_l2(rigid.receiver_pressure, p_r) > 10 * RECEIVER_RTOL


def open_slab(W=0.8, H=0.3, h=0.02):
    """The rectangle W x H on the ground as an open section (its three sides; the ground closes it)."""
    nodes = Section.rectangle(W, H, max_element_length=h).nodes
    first_up = int(np.argmax((nodes[:, 0] == nodes[:, 0].max()) & (nodes[:, 1] == 0)))
    return Section(np.concatenate([nodes[first_up:], nodes[:1]]), closed=False)


@pytest.mark.parametrize("kx,method", [(2.0, "chief"), (0.0, "burton-miller"), (15.0, "chief")])
def test_open_slab_on_the_impedance_ground_reproduces_the_exact_field(kx, method):
    freq = 500.0
    sec = open_slab()
    srcs, amps = [(0.15, 0.12), (-0.2, 0.2)], [1.0, 0.5j]
    sol, p_s, p_r = exact_field_problem(sec, srcs, amps, freq, kx, DB_GRASS, RECEIVERS[[0, 1, 2, 3, 6]], method)
    tol = BM_RTOL if method == "burton-miller" else SURFACE_RTOL
    assert rel_l2(sol.surface_pressure, p_s, sec.lengths) < tol
    corner = np.min(np.stack([sec.starts[:, 1], sec.ends[:, 1]]), axis=0) <= 0.0    # the two elements at the ground
    assert rel_l2(sol.surface_pressure[~corner], p_s[~corner], sec.lengths[~corner]) < tol
    assert rel_l2(sol.receiver_pressure, p_r) < tol
    # the closed rectangle (bottom on the ground, inactive) is the same problem
    closed = Section.rectangle(0.8, 0.3, max_element_length=0.02)
    vn = np.zeros(closed.n_elements, complex)
    a = closed._ground_setup(DB_GRASS)
    vn[a] = sol.vn
    sol_c = quiet(closed.solve, freq, kx, vn, RECEIVERS[[0, 1, 2, 3, 6]], ground=DB_GRASS, method=method)
    np.testing.assert_allclose(sol_c.surface_pressure[a], sol.surface_pressure, rtol=SAME_RTOL)


def test_tabulated_solutions_with_the_impedance_ground():
    sec = open_slab(0.6, 0.25, 0.03)
    freq, ground = 600.0, ImpedanceGround(0.3 + 0.2j)
    k = 2 * np.pi * freq / C
    shapes = np.stack([sec.normals[:, 1], np.cos(np.arange(sec.n_elements) * 0.4)], axis=1)
    rec = np.array([[0.0, 2.0], [2.0, 0.1]])
    ke_values = [k, 0.5 * k, -0.7j * k]
    table = tabulate(sec, freq, ke_values, shapes, rec, ground=ground)
    assert table.ground is ground and table.admittance == 0.3 + 0.2j
    for i, ke in enumerate(ke_values):
        kx = np.sqrt(k * k - complex(ke) ** 2).real
        sol = sec.solve(freq, kx, shapes[:, 1], rec, ground=ground)
        np.testing.assert_allclose(sol.surface_pressure, table.surface_pressure[i, :, 1], rtol=SAME_RTOL)
        np.testing.assert_allclose(sol.receiver_pressure, table.receiver_pressure[i, :, 1], rtol=SAME_RTOL)
    assert table.scale(freq) == 1.0
    with pytest.raises(ParameterError) as exc:
        table.scale(2 * freq)                  # k beta changes with the frequency: no rescaling
    assert exc.value.field == "freq"
    # the evanescent row: a lossy ground absorbs power even without a far field
    assert table.power[2, 0] > 0


# ----------------------------------------------------------------------------- 4. power balance


def gauss_panels(lo, hi, n_panels, n=16):
    x, w = leggauss(n)
    edges = np.linspace(lo, hi, n_panels + 1)
    h = np.diff(edges)[:, None]
    return (edges[:-1, None] + 0.5 * h * (x + 1)).ravel(), (0.5 * h * w).ravel()


@pytest.mark.parametrize("kx_over_k,beta", [(0.6, 0.5 + 0.5j), (0.0, 0.2 - 0.1j)])
def test_power_balance_with_ground_absorption(kx_over_k, beta):
    """W_surface = flux through a half circle of radius R + int_{-R}^{R} Re(beta) |p(y, 0)|^2 / (2 rho c) dy.

    The ground absorbs v_n = (dp/dz) / (i w rho) = k beta p / (w rho) = beta p / (rho c): with the 3D k.
    Had the admittance acted with k_e, the absorbed power would carry a factor k_e / k."""
    freq = 700.0
    k = 2 * np.pi * freq / C
    kx = kx_over_k * k
    ground = ImpedanceGround(beta)
    sec = Section.circle(0.15, 96, center=(0.1, 0.35))
    th_el = np.arctan2(sec.midpoints[:, 1] - 0.35, sec.midpoints[:, 0] - 0.1)
    vn = np.cos(th_el - 0.4) + 0.3j * np.sin(2 * th_el)
    R = 4.0                      # k_e R = 41 (kx = 0.6 k) and 51: the arc is 6.5 and 8 wavelengths long
    th = np.linspace(0.0, np.pi, 181)
    w_th = np.full(len(th), np.pi / 180)
    w_th[[0, -1]] *= 0.5
    er = np.stack([np.cos(th), np.sin(th)], axis=1)
    sol = sec.solve(freq, kx, vn, np.array([0.1, 0.0]) + R * er, ground=ground)
    v_r = np.sum(sol.receiver_velocity * er, axis=1)
    W_arc = np.sum(0.5 * np.real(sol.receiver_pressure * np.conj(v_r)) * R * w_th)
    yg, wg = gauss_panels(-R, R, 16)
    on_ground = sec.solve(freq, kx, vn, np.stack([yg + 0.1, np.zeros_like(yg)], axis=1), ground=ground)
    p_g = on_ground.receiver_pressure
    W_abs = np.sum(beta.real * np.abs(p_g) ** 2 / (2 * RHO * C) * wg)
    assert W_abs > 0.1 * sol.power                             # the ground takes a large share (measured 50 %)
    assert W_arc + W_abs == pytest.approx(sol.power, rel=POWER_BALANCE_RTOL)
    # the normal velocity at the ground is beta p / (rho c), from the BEM's own gradient
    v_z = on_ground.receiver_velocity[:, 1]
    np.testing.assert_allclose(-v_z, beta * p_g / (RHO * C), rtol=VELOCITY_RTOL, atol=VELOCITY_RTOL * np.max(np.abs(v_z)))
    if kx_over_k > 0:
        ke = math.sqrt(k * k - kx * kx)
        assert abs(W_arc + W_abs * ke / k - sol.power) > 10 * POWER_BALANCE_RTOL * sol.power


def test_evanescent_power_is_the_ground_absorption():
    """Below the radiation cone no power reaches the far field; a lossy ground still absorbs the
    near field's power: surface power = ground absorption (the field decays like exp(-kappa r))."""
    freq = 700.0
    k = 2 * np.pi * freq / C
    beta = 0.5 + 0.5j
    sec = Section.circle(0.15, 96, center=(0.0, 0.3))
    th_el = np.arctan2(sec.midpoints[:, 1] - 0.3, sec.midpoints[:, 0])
    yg, wg = gauss_panels(-3.0, 3.0, 48)
    sol = sec.solve(freq, 1.3 * k, np.cos(th_el + 0.3), np.stack([yg, np.zeros_like(yg)], 1), ground=ImpedanceGround(beta))
    W_abs = np.sum(beta.real * np.abs(sol.receiver_pressure) ** 2 / (2 * RHO * C) * wg)
    assert sol.power > 0
    assert W_abs == pytest.approx(sol.power, rel=POWER_BALANCE_RTOL)


# ----------------------------------------------------------------------------- 5. bad input


def err_field(fn):
    with pytest.raises(ParameterError) as exc:
        fn()
    return exc.value.field


def test_bad_ground_input_is_refused():
    assert err_field(lambda: ImpedanceGround(-0.1 + 0.2j)) == "admittance"        # active, not passive
    assert err_field(lambda: ImpedanceGround(complex(np.nan, 0.1))) == "admittance"
    assert err_field(lambda: ImpedanceGround(np.inf)) == "admittance"
    assert err_field(lambda: ImpedanceGround("0.5")) == "admittance"
    assert err_field(lambda: ImpedanceGround(True)) == "admittance"
    assert err_field(lambda: ImpedanceGround.delany_bazley(-2e5)) == "flow_resistivity"
    assert err_field(lambda: ImpedanceGround.delany_bazley(0.0)) == "flow_resistivity"
    assert err_field(lambda: ImpedanceGround.delany_bazley(np.nan)) == "flow_resistivity"
    assert err_field(lambda: ImpedanceGround.delany_bazley("grass")) == "flow_resistivity"
    msg = str(pytest.raises(ParameterError, lambda: ImpedanceGround(-1.0)).value)
    assert msg.startswith("admittance:") and "passive" in msg
    sec = Section.rectangle(1.0, 0.5, n_per_side=8)
    g = ImpedanceGround(0.5 + 0.5j)
    assert err_field(lambda: sec.solve(500.0, 1.0, 1.0, [[2.0, -1.0]], ground=g)) == "receivers"   # below the ground
    below = Section.rectangle(1.0, 0.5, n_per_side=4, center_bottom=(0.0, -0.1))
    assert err_field(lambda: below.solve(500.0, 1.0, 1.0, ground=g)) == "ground"
    assert err_field(lambda: sec.solve(500.0, 1.0, 1.0, ground=0.5)) == "ground"
    assert err_field(lambda: sec.solve(500.0, 1.0, 1.0, ground="impedance")) == "ground"
    assert err_field(lambda: halfspace_greens_function([[0.0, 1.0]], [0.0, 0.5], 500.0, 3.0, None)) == "ground"
    assert err_field(lambda: halfspace_greens_function([[0.0, -1.0]], [0.0, 0.5], 500.0, 3.0, g)) == "points"
    assert err_field(lambda: halfspace_greens_function([[0.0, 1.0]], [0.0, 0.5], 500.0, 3.0 + 1j, g)) == "ke"
    with pytest.warns(UserWarning, match="Delany-Bazley"):
        ImpedanceGround.delany_bazley(2e5).admittance_at(50.0)       # X = 3e-4: outside 0.01 < X < 1


def test_delany_bazley_convention():
    """exp(+i w t): Z_s / (rho c) = 1 + 0.0571 X^-0.754 - 0.087i X^-0.732 -- stiffness-like (Im Z < 0),
    passive (Re beta > 0); inside its range no warning."""
    g = ImpedanceGround.delany_bazley(1e4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = 1000.0
        X = RHO * f / 1e4
        zn = g.normalized_impedance_at(f, RHO)
        assert zn == pytest.approx(1 + 0.0571 * X ** -0.754 - 0.087j * X ** -0.732, rel=1e-14)
        assert zn.imag < 0 and g.admittance_at(f, RHO).real > 0
    assert repr(g) == "ImpedanceGround.delany_bazley(flow_resistivity=10000)"
    assert ImpedanceGround(0.5 + 0.5j) == ImpedanceGround(0.5 + 0.5j) != g


# ----------------------------------------------------------------------------- 6. cost


TIMING_SCRIPT = """
import time, warnings, numpy as np
from slabtrack.bem import Section, ImpedanceGround
from slabtrack.noise import open_on_ground
from slabtrack.sections import uic60_rail_profile
sec = Section(open_on_ground(uic60_rail_profile()), closed=False).refined(0.0035)
vn = sec.normals[:, 1].astype(complex)
best = {}
for name, ground in (("rigid", "rigid"), ("impedance", ImpedanceGround(0.5 + 0.5j))):
    sec.solve(2000.0, 2.0, vn, ground=ground)                      # CHIEF points are cached per section
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        sec.solve(2000.0 + i, 2.0, vn, ground=ground)
        times.append(time.perf_counter() - t0)
    best[name] = min(times)
print(sec.n_elements, best["rigid"], best["impedance"])
"""


def test_impedance_solve_costs_less_than_ten_rigid_solves():
    # Timed in a child process with single-threaded OpenBLAS (as test_bem.py's timing test).
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(pathlib.Path(bem.__file__).parents[1]),
                                          os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", TIMING_SCRIPT], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    n, t_rigid, t_imp = out.stdout.strip().splitlines()[-1].split()
    assert 100 <= int(n) <= 200
    assert float(t_imp) < TIME_RATIO_LIMIT * float(t_rigid)


# ----------------------------------------------------------------------------- 7. the noise tool


@pytest.fixture(scope="module")
def slab_tables():
    from slabtrack.bands import third_octave_bands
    from slabtrack.noise import RadiationTable, default_sections
    from slabtrack.params import TrackSpec
    _, slab_for = default_sections(TrackSpec.default())
    ke_max = 2 * np.pi * third_octave_bands(400.0, 630.0).upper[-1] / C
    soft = ImpedanceGround.delany_bazley(1e4)      # X = 0.05-0.08 at 400-630 Hz: inside the fit's range
    rigid = RadiationTable.build("slab", slab_for, ke_max, n=8, directivity_freqs=(500.0,))
    imp = RadiationTable.build("slab", slab_for, ke_max, n=8, directivity_freqs=(500.0,), ground=soft,
                               ratio_freqs=(400.0, 630.0))
    return slab_for, soft, rigid, imp


def test_noise_slab_table_with_an_impedance_ground(slab_tables):
    """The slab's radiation table with a lossy ground: the rigid k_e table times P_imp / P_rigid
    from the BEM at (f, k_e / k); the ratio is near 1 for steep radiation and small for
    near-axial components (their effective admittance beta k / k_e is large), and the grazing
    directivity collapses. Measured (sigma = 1e4 Pa s/m^2, beta(500 Hz) = 0.56 + 0.26i): ratio 0.13-0.14
    at k_e / k = 0.02, within 2.7 % of 1 for k_e / k >= 0.25; D(0 deg) 0.065 -> 2e-5; the slab's
    band powers of a moving unit load at 500 Hz change by less than 0.004 dB."""
    slab_for, soft, rigid, imp = slab_tables
    np.testing.assert_array_equal(imp.power, rigid.power)
    assert imp.ground == repr(soft) and rigid.ground == "rigid" and rigid.ratio.size == 0
    f, nu = 400.0, float(imp.ratio_nu[2])
    k = 2 * np.pi * f / C
    kx = k * math.sqrt(1 - nu * nu)
    sec, vn = slab_for(f)
    direct = sec.solve(f, kx, vn, ground=soft).power / sec.solve(f, kx, vn, ground="rigid").power
    assert float(imp.ground_ratio(f, nu)) == pytest.approx(direct, rel=SAME_RTOL)
    np.testing.assert_allclose(imp.power_25d(2 * np.pi * f, kx), direct * rigid.power_25d(2 * np.pi * f, kx),
                               rtol=SAME_RTOL)
    steep = imp.ratio_nu >= 0.25
    assert np.all(np.abs(imp.ratio[:, steep] - 1) < 0.05)
    assert np.all(imp.ratio[:, 0] < 0.5)
    assert imp.directivity[0, 0] < 0.01 * rigid.directivity[0, 0]


def test_noise_option_reaches_the_slab_table(tmp_path, monkeypatch, slab_tables):
    """noise_from_results(ground_flow_resistivity=...) builds the slab's table with that
    Delany-Bazley ground (and the ratio frequencies), the rail's with its rigid slab top."""
    from slabtrack import noise
    from test_noise import _synthetic_run
    run = _synthetic_run(tmp_path / "run", 500.0, 100.0, T=0.2)
    calls = []

    class Reached(Exception):
        pass

    def fake_build(name, section_for, ke_max, **kw):
        calls.append((name, kw))
        if name == "slab":
            raise Reached
        return slab_tables[2]

    monkeypatch.setattr(noise.RadiationTable, "build", staticmethod(fake_build))
    with pytest.raises(Reached):
        noise.noise_from_results(run, None, band_range=(400.0, 630.0), points_per_band=1,
                                 ground_flow_resistivity=1e4)
    (rail_name, rail_kw), (slab_name, slab_kw) = calls
    assert rail_name == "rail" and "ground" not in rail_kw
    assert slab_name == "slab" and slab_kw["ground"] == ImpedanceGround.delany_bazley(1e4)
    np.testing.assert_allclose(slab_kw["ratio_freqs"], [10 ** 2.6, 10 ** 2.8], rtol=1e-12)     # the exact band centres
    assert err_field(lambda: noise.noise_from_results(run, None, band_range=(400.0, 630.0),
                                                      ground_flow_resistivity=-1.0)) == "ground_flow_resistivity"
