"""Physics checks of the track core against closed forms and internal consistency.

References used here are written independently of the product: the infinite beam on a
continuous two-layer (pad - mass - layer) foundation by polynomial roots and residues in numpy,
the static Winkler-beam compliance, and relations that any correct periodic solution obeys.
"""
import numpy as np
import pytest
from scipy.integrate import trapezoid

from slabtrack import Track
from slabtrack.track import DB_PER_NEPER

# The smeared limit replaces fasteners at 0.05 m by a continuous layer; the discreteness error is
# of order (k d)^2 / 12 < 0.3 % for rail wavenumbers k < 6 rad/m (f <= 2 kHz), so 1 % is a fair test.
SMEARED_TOL = 1e-2
# Static compliance at 0.01 Hz with no damping: inertia enters as (w/w0)^2 ~ 1e-8, discreteness as
# (beta d)^4 ~ 1e-6; the quadrature is converged to 1e-9.
STATIC_TOL = 1e-4
# The moving-load integral (whole b line) must reproduce the folded stationary integral: at v = 0 the
# default wavenumber grid is converged to <= 2e-4 (rail) and 3e-4 (slab), measured 100-4000 Hz. At small v the envelope departs linearly in v: the load's memory
# v*tau (tau = 2/(eta w) ~ 30 ms for the lightly damped pinned-pinned wave) over the scale on which the
# receptance varies near a fastener gives ~2e-2 per m/s at 945 Hz, so v = 1e-3 m/s adds ~2e-5.
SLOW_SPEED_TOL = 5e-4
# Trapezoidal integration (5 mm steps, kinks on nodes) over the cells where the response exceeds
# 1e-4 of the load point; measured residuals are below 3e-4.
EQUILIBRIUM_TOL = 1e-3
# Rail reciprocity of the Floquet solution holds to the BZ quadrature tolerance (1e-9) times the
# conditioning of the fastener system.
RECIPROCITY_TOL = 1e-7
# Far from the load the least-attenuated Bloch wave dominates the transfer receptance: its decay per
# cell must match the dispersion result; the second wave (> 3 dB per cell more) leaves < 3 % error.
BLOCH_DECAY_TOL = 0.03


def rail_constants(spec):
    E, G, rho, A, I, kappa, eta = (spec[f"rail.{k}"] for k in ("E", "G", "rho", "A", "I", "kappa", "loss_factor"))
    return dict(EI=E * I, kGA=kappa * G * A, rhoA=rho * A, rhoI=rho * I, eta=eta)


def infinite_beam_receptance(c, w, s, x, timoshenko=True):
    """Infinite beam on a foundation s (complex, N/m^2) under a unit point force, by residues.

    1/D(b) = N(b)/P(b) with P a quartic in b; for x >= 0 close in the upper half plane:
    u(x) = i * sum_{Im b_j > 0} N(b_j) exp(i b_j x) / P'(b_j).
    """
    eh = 1 + 1j * c["eta"]
    EI, kGA = c["EI"] * eh, c["kGA"] * eh
    if timoshenko:
        num = np.poly1d([EI, 0.0, kGA - c["rhoI"] * w**2])
        p1 = np.poly1d([kGA, 0.0, s - c["rhoA"] * w**2])
        P = p1 * num - np.poly1d([kGA**2, 0.0, 0.0])
    else:
        num = np.poly1d([1.0])
        P = np.poly1d([EI, 0.0, 0.0, 0.0, s - c["rhoA"] * w**2])
    roots = P.roots
    up = roots[roots.imag > 0]
    assert len(up) == 2
    dP = P.deriv()
    x = np.abs(np.atleast_1d(x))[:, None]
    return (1j * num(up) * np.exp(1j * up * x) / dP(up)).sum(axis=1)


def smeared_track(model="timoshenko", spacing=0.05, damping=True):
    """Sleeper support with fasteners so close that it approximates a continuous two-layer foundation."""
    sp, ms, sb = 60e6 / 0.65, 637.5, 1.2e9  # pad [N/m^2], support mass [kg/m], layer [N/m^2]
    changes = {
        "rail.model": model,
        "support.type": "sleepers",
        "fastener.spacing": spacing,
        "fastener.per_slab": 1,
        "fastener.first_offset": spacing / 2,
        "fastener.stiffness": sp * spacing,
        "sleeper.mass": ms * spacing,
        "sleeper.ballast_stiffness": sb * spacing,
    }
    if damping:
        changes.update({"fastener.loss_factor": 0.25, "sleeper.ballast_loss_factor": 0.2})
    else:
        changes.update({"fastener.loss_factor": 0.0, "sleeper.ballast_loss_factor": 0.0, "rail.loss_factor": 0.0})
    return Track(Track.default().spec.with_changes(changes)), (sp, ms, sb)


@pytest.mark.parametrize("model", ["timoshenko", "euler"])
def test_smeared_limit_equals_two_layer_foundation(model):
    track, (sp, ms, sb) = smeared_track(model)
    c = rail_constants(track.spec)
    x0 = 0.025  # over a fastener
    xs = np.array([x0, x0 + 0.5, x0 + 2.0])
    freqs = np.array([20.0, 100.0, 180.0, 250.0, 500.0, 1000.0, 2000.0])
    H = track.rail_receptance(x0, xs, freqs)
    for i, f in enumerate(freqs):
        w = 2 * np.pi * f
        spc, sbc = sp * (1 + 0.25j), sb * (1 + 0.2j)
        s = spc * (sbc - ms * w**2) / (spc + sbc - ms * w**2)
        ref = infinite_beam_receptance(c, w, s, xs - x0, timoshenko=(model == "timoshenko"))
        err = np.abs(H[i] - ref) / np.abs(ref[0])
        assert err.max() < SMEARED_TOL, (f, err)


def test_static_compliance_of_smeared_euler_track():
    track, (sp, ms, sb) = smeared_track("euler", damping=False)
    c = rail_constants(track.spec)
    s = sp * sb / (sp + sb)
    beta = (s / (4 * c["EI"])) ** 0.25
    static = beta / (2 * s)  # Euler beam on a Winkler foundation, deflection under a unit force
    u = track.rail_receptance(0.025, [0.025], [0.01])[0, 0]
    assert abs(u - static) / static < STATIC_TOL
    # and the deflection line beta x: w(x)/w(0) = exp(-beta x)(cos beta x + sin beta x)
    x = np.array([0.525, 1.025])
    ux = track.rail_receptance(0.025, x, [0.01])[0]
    bx = beta * (x - 0.025)
    assert np.allclose(ux.real / static, np.exp(-bx) * (np.cos(bx) + np.sin(bx)), atol=STATIC_TOL * 10)


def test_low_frequency_receptance_tends_to_static_compliance():
    """Default track without damping: the receptance flattens to a real static compliance."""
    spec = Track.default().spec.with_changes({"fastener.loss_factor": 0.0, "support.loss_factor": 0.0,
                                              "rail.loss_factor": 0.0, "slab.loss_factor": 0.0})
    t = Track(spec)
    u = t.rail_receptance(3.55, [3.55], [0.5, 1.0, 2.0])[:, 0]
    assert np.all(np.abs(u.imag) < 1e-9 * np.abs(u))
    # Below all resonances u(f) = u_static (1 + c f^2): the three values fit that law.
    c = (u[2] / u[1] - 1) / (2.0**2 - 1.0)
    assert abs(u[0] / u[1] - (1 + c * 0.25) / (1 + c)) < 1e-6 and abs(c) < 1e-3


@pytest.mark.parametrize("freq,damped", [(2.0, True), (100.0, True), (400.0, True)])
def test_dynamic_equilibrium_of_the_whole_track(freq, damped):
    """The unit load is balanced by the layer and the inertia of rail and slabs:
    1 = int (k_s - m_s w^2) w_slab dx - rho A w^2 int u_rail dx, over all the cells that move."""
    spec = Track.default().spec
    if not damped:
        spec = spec.with_changes({"fastener.loss_factor": 0.0, "support.loss_factor": 0.0,
                                  "rail.loss_factor": 0.0, "slab.loss_factor": 0.0})
    t = Track(spec)
    w = 2 * np.pi * freq
    ks = spec["support.stiffness_per_length"] * (1 + 1j * spec["support.loss_factor"])
    ms = spec["slab.rho"] * spec["slab.width_half"] * spec["slab.thickness"]
    rhoA = spec["rail.rho"] * spec["rail.A"]
    Ls, L = spec["slab.length"], t.cell_length
    h = 0.005  # the fasteners, the load and the slab ends are grid nodes (kinks of the fields)
    s = np.linspace(0.0, Ls, int(round(Ls / h)) + 1)
    x = np.linspace(0.0, L, int(round(L / h)) + 1)
    total = 0.0
    cells = 14 if damped else 2  # until the response is below 1e-4 of the load point (0.7 dB/m at 400 Hz)
    for j in range(-cells, cells + 1):
        ws = t.slab_receptance(3.55, j * L + s, [freq])[0]
        ur = t.rail_receptance(3.55, j * L + x, [freq])[0]
        total += (ks - ms * w**2) * trapezoid(ws, s) - rhoA * w**2 * trapezoid(ur, x)
    assert abs(total - 1.0) < EQUILIBRIUM_TOL


def test_reciprocity_rail_and_transfer():
    t = Track.default()
    f = [80.0, 630.0, 2500.0]
    a = t.rail_receptance(0.9, [8.2], f)[:, 0]
    b = t.rail_receptance(8.2, [0.9], f)[:, 0]
    assert np.all(np.abs(a - b) <= RECIPROCITY_TOL * np.abs(a))


@pytest.mark.parametrize("freq", [100.0, 945.0, 2000.0])
def test_slow_moving_load_equals_stationary(freq):
    t = Track.default()
    ps = np.array([0.3, 0.625, 3.225, 6.4, 6.47])  # fastener, mid-span, middle bay, slab end, gap
    m = t.moving_load(1e-3, freq, ps)
    st = np.array([t.rail_receptance(p, [p], [freq])[0, 0] for p in ps])
    sl = np.array([t.slab_receptance(p, [p], [freq])[0, 0] for p in ps])
    assert np.max(np.abs(m.rail - st) / np.abs(st)) < SLOW_SPEED_TOL
    assert np.max(np.abs(m.slab - sl) / np.abs(sl)) < SLOW_SPEED_TOL


def test_harmonics_rebuild_the_envelope():
    """sum_n A_n exp(i 2 pi n p / L) converges to the closed-form envelope (kinks at fasteners: n^-2)."""
    t = Track.default()
    L = t.cell_length
    ps = np.linspace(0.0, L, 52, endpoint=False)
    m = t.moving_load(83.33, 1000.0, ps, n_harmonics=200)
    rebuilt = (m.harmonics[None, :] * np.exp(2j * np.pi * np.outer(ps, m.orders) / L)).sum(axis=1)
    err = np.abs(rebuilt - m.rail) / np.abs(m.rail).max()
    assert err.max() < 5e-3
    # The parametric sidebands of the fastener passing frequency (n = +-10) dominate the others.
    h = np.abs(m.harmonics)
    i0 = list(m.orders).index(0)
    assert h[i0 - 10] > 5 * np.delete(h, [i0, i0 - 10, i0 + 10])[150:250].max()


@pytest.mark.parametrize("freq", [400.0, 1500.0, 3000.0])
def test_bloch_wave_decay_matches_far_field_of_transfer_receptance(freq):
    t = Track.default()
    L = t.cell_length
    x0 = 3.225
    xs = x0 + L * np.arange(4, 9)
    u = t.rail_receptance(x0, xs, [freq])[0]
    per_cell_db = -20 * np.log10(np.abs(u[1:] / u[:-1]))
    q = t.dispersion([freq]).wavenumbers[0]
    least = q[np.argmax(q.imag)]
    expected = -DB_PER_NEPER * least.imag * L
    assert abs(per_cell_db.mean() - expected) < BLOCH_DECAY_TOL * expected + 0.02


def test_critical_speed_is_physical():
    t = Track.default()
    v = t.critical_speed()
    assert 300.0 < v < 2000.0
    with pytest.raises(ValueError, match="speed"):
        t.moving_load(1.01 * v, 100.0, [0.0])


# The fixed-frame spectrum is the raw wavenumber integrand: it omits the free-rail tail beyond
# |b| = 320 rad/m (~2e-3 of the load-point response, and no radiation at all there), and its
# harmonic series converges like 1/H at the slab's discontinuities (ends, gap) and fastener kinks.
SPECTRUM_RAIL_TOL = 5e-3
SPECTRUM_SLAB_TOL = {"separate_slabs": 1e-2, "continuous_slab": 1e-3}


@pytest.mark.parametrize("support", ["separate_slabs", "continuous_slab"])
def test_fixed_frame_spectrum_rebuilds_the_moving_frame_envelope(support):
    """Summing the (b, n) components at the load position x = v t gives the envelope back."""
    t = Track(Track.default().spec.with_changes({"support.type": support}))
    v, f, H = 83.33, 500.0, 100
    sp = t.moving_spectrum(v, f, H)
    for p in (3.225, 1.1):
        m = t.moving_load(v, f, [p])
        carrier = np.exp(-2j * np.pi * f * p / v)
        rail = sp.field("rail", p, p / v) * carrier
        slab = sp.field("slab", p, p / v) * carrier
        assert abs(rail - m.rail[0]) < SPECTRUM_RAIL_TOL * abs(m.rail[0])
        assert abs(slab - m.slab[0]) < SPECTRUM_SLAB_TOL[support] * abs(m.slab[0])


@pytest.mark.parametrize("freq", [100.0, 950.0])
def test_pad_force_envelope_equals_stationary_pad_force(freq):
    """At v -> 0 the force in the fastener nearest the load is k_p (u_rail - w_slab) at that fastener
    for a stationary load at the load position (two independent stationary receptances)."""
    t = Track.default()
    spec = t.spec
    kp = spec["fastener.stiffness"] * (1 + 1j * spec["fastener.loss_factor"])
    cases = [(3.55, 3.55), (3.30, 3.55), (6.40, 6.15), (0.05, 0.30)]  # (load position, nearest fastener)
    m = t.moving_load(1e-3, freq, [p for p, _ in cases])
    for i, (p, a) in enumerate(cases):
        u = t.rail_receptance(p, [a], [freq])[0, 0]
        w = t.slab_receptance(p, [a], [freq])[0, 0]
        ref = kp * (u - w)
        assert abs(m.pad[i] - ref) < SLOW_SPEED_TOL * abs(ref) + 1e-6, (p, m.pad[i], ref)
