"""Wheels coupled through the track: the cross moving Green's functions and the multi-contact FMU.

The core's response at an offset xi from a moving harmonic load (``Track.moving_load(...,
offset=xi)``) is checked against three independent references: the stationary transfer receptance
(a different algorithm: the folded Brillouin-zone sum) for a standing load, the time-stepped FE
track of ``fe_track.py`` for a moving one, and the reciprocity of the moving system. The FMU with
several contacts (``slabtrack fmu --wheels``) is checked against the core, against single-contact
FMUs far apart, and through the co-simulation against the closed form of linearized contacts on a
sinusoidal roughness, with the full vehicle's 8 x 8 receptance matrix.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fe_track import FETrack
from fmu_driver import SMALL, Unit
from test_cosim import _fit
from test_fe_validation import N_CELLS, viscous_spec
from slabtrack import simulate
from slabtrack.errors import ParameterError
from slabtrack.fmu import packaged_fmu, write_fmu
from slabtrack.track import Track
from slabtrack.vehicle import load_vehicle

V = 83.33
F_REF = 500.0
DOCS = Path(__file__).resolve().parents[2] / "docs" / "validation"

# Tolerances (relative to the largest value compared unless said otherwise).
#: standing load: the moving-load integral at v = 0 against the stationary sum (harmonics |n| <= 200
#: and the wavenumber step; docs/theory.md, "Several contacts"): worst 8.7e-4, at 17.5 m.
STANDING_TOL = 2e-3
#: moving load against the time-stepped FE (the point response passes at 3 %: the same tolerance).
FE_TOL = 0.03
#: reciprocity holds to the quadrature's rounding: the two sides are separate integrals.
RECIPROCITY_TOL = 1e-6
#: the FMU's cross output against the core's envelope (the single-contact FMU's 1 % at the default
#: settings, with 40 harmonics).
FMU_CROSS_TOL = 1e-2
#: far limit: contacts 150 m apart answer as single-contact FMUs to this (what the band-limited
#: kernel folds back of a response that arrives after its memory, about 40 dB down at 150 m).
FAR_TOL = 1e-3
#: directional derivative matrix against a finite difference.
DERIVATIVE_TOL = 1e-6
#: the co-simulation's contact forces against the 8 x 8 closed form (the issue's 3 %).
CLOSED_FORM_TOL = 0.03

#: FMU settings for the accuracy checks: the defaults (1e-4 s, 0.1 s, 200 phases), 40 harmonics.
ACCURATE = {"internal_step": 1e-4, "kernel_length": 0.1, "kernel_phases": 200, "kernel_harmonics": 40}


@pytest.fixture(scope="module")
def kv_track():
    return Track.default().kelvin_voigt_equivalent(F_REF)


def hold(f, dt):
    x = math.pi * f * dt
    return (math.sin(x) / x) ** 2


# ----------------------------------------------------------------------------- the core
def test_cross_term_of_a_standing_load_is_the_stationary_transfer_receptance():
    """v = 0: E(p; xi) is the transfer receptance from p to p + xi, computed by the stationary
    Brillouin-zone sum (another algorithm), over a cell of load positions."""
    t = Track.default()
    p = np.linspace(0.0, t.cell_length, 14, endpoint=False) + 0.01
    worst = 0.0
    for f in (50.0, 300.0, 1000.0, 2500.0):
        point = np.abs(t.rail_receptance(p[0], [p[0]], [f])[0, 0])
        together = t.moving_load_offsets(0.0, f, p, (0.65, 2.5, -2.5, 17.5), n_harmonics=200)  # one pass
        for xi, m_all in zip((0.65, 2.5, -2.5, 17.5), together):
            m = t.moving_load(0.0, f, p, n_harmonics=200, offset=xi)
            ref = np.array([t.rail_receptance(x, [x + xi], [f])[0, 0] for x in p])
            # relative to the larger of the transfer and a thousandth of the point receptance (at
            # 50 Hz and 17.5 m the transfer is 1e-9 of the point: nothing is left to compare)
            floor = max(np.abs(ref).max(), 1e-3 * point)
            err = np.abs(m.rail - ref).max() / floor
            worst = max(worst, err, np.abs(m_all.rail - ref).max() / floor)
            assert err < STANDING_TOL, (f, xi, err)
            assert np.abs(m_all.rail - ref).max() / floor < STANDING_TOL, (f, xi)
    print(f"standing load, cross term vs stationary transfer receptance: worst {worst:.2e}")


@pytest.mark.slow
def test_moving_cross_term_matches_the_time_stepped_fe():
    """50 m/s, 500 Hz, viscous damping: the rail 2.5 m ahead of and behind the moving load, the
    product against the FE track's Newmark run (both observers in one run)."""
    freq, speed = 500.0, 50.0
    spec = viscous_spec(freq)
    tr = Track(spec)
    fe = FETrack(spec.to_dict(), n_cells=N_CELLS)
    p = np.arange(0.0, tr.cell_length, 0.5)
    offsets = [2.5, -2.5]
    fe_rail, _, info = fe.moving_load_envelope(speed, freq, p, return_info=True, observer_offset=offsets)
    rows = []
    for k, xi in enumerate(offsets):
        m = tr.moving_load(speed, freq, p, offset=xi)
        err = float(np.abs(m.rail - fe_rail[k]).max() / np.abs(fe_rail[k]).max())
        spread = float(np.abs(info["rail_per_cell"][k] - fe_rail[k]).max() / np.abs(fe_rail[k]).max())
        rows.append({"offset_m": xi, "freq_Hz": freq, "speed_m_per_s": speed, "rel_error": err, "fe_spread": spread,
                     "max_abs_m_per_N": float(np.abs(fe_rail[k]).max())})
        print(f"offset {xi:+g} m: product vs FE {err:.2e} (FE cell spread {spread:.1e})")
        assert err < FE_TOL
    # ahead and behind differ (the moving frame is not symmetric): the test sees the direction
    assert abs(rows[0]["max_abs_m_per_N"] / rows[1]["max_abs_m_per_N"] - 1.0) > 0.01
    DOCS.mkdir(parents=True, exist_ok=True)
    (DOCS / "multi_contact_fe.json").write_text(json.dumps(rows, indent=1) + "\n")


def test_moving_cross_terms_obey_reciprocity():
    """The track is reciprocal in the fixed frame, g(x, x', tau) = g(x', x, tau). For contacts
    moving at v this gives h^v_ij(X_j(t), s) = h^-v_ji(X_i(t) - v s, s), and with the cell's mirror
    symmetry about c (x -> 2c - x turns -v into v) the harmonics at one offset xi satisfy
        A_n(xi; W) = exp(-2 pi i n (2c - xi) / L) A_-n(xi; W + 2 pi n v / L)
    (docs/theory.md, "Several contacts"): a relation between two separate integrals."""
    t = Track.default()
    L = t.cell_length
    a = np.asarray(t.fastener_positions)
    c = 0.5 * (a[0] + a[-1])
    assert np.allclose(np.sort(2 * c - a), a) and abs(c - 0.5 * (t.spec["slab.length"])) < 1e-12  # mirror-symmetric cell
    H = 40
    worst = 0.0
    for xi in (2.5, -2.5, 17.5):
        for f in (200.0, 900.0):
            A = t.moving_load(V, f, [0.0], n_harmonics=H, offset=xi).harmonics
            scale = np.abs(A).max()
            assert np.abs(A[H + 1:H + 6]).max() > 1e-3 * scale  # sidebands that are there
            for n in range(1, 6):
                B = t.moving_load(V, f + n * V / L, [0.0], n_harmonics=H, offset=xi).harmonics
                rhs = np.exp(-2j * np.pi * n * (2 * c - xi) / L) * B[H - n]
                err = abs(A[H + n] - rhs) / scale
                worst = max(worst, err)
                assert err < RECIPROCITY_TOL, (xi, f, n, err)
    print(f"reciprocity of the moving cross terms: worst {worst:.1e}")


def test_cross_term_decays_at_the_rate_of_the_least_attenuated_bloch_wave():
    """Far limit, standing load: one cell further away the cross term is smaller by
    |exp(-i q L)| of the least attenuated Bloch wave (and the wheels uncouple as the offset grows)."""
    t = Track.default()
    L = t.cell_length
    for f in (300.0, 1000.0):
        q = t.dispersion([f]).wavenumbers[0, 0]  # sorted by attenuation: the least attenuated
        ratio_bloch = math.exp(q.imag * L)
        mags = [np.abs(t.moving_load(0.0, f, [1.0], n_harmonics=120, offset=xi).rail[0])
                for xi in (30.0, 30.0 + L, 30.0 + 2 * L)]
        ratios = [mags[1] / mags[0], mags[2] / mags[1]]
        print(f"{f:g} Hz: cell ratios {ratios}, Bloch {ratio_bloch:.4f}")
        for r in ratios:
            assert abs(r / ratio_bloch - 1.0) < 0.02
        assert mags[2] < mags[0]


# ----------------------------------------------------------------------------- the FMU
@pytest.fixture(scope="module")
def two_contacts(tmp_path_factory):
    return write_fmu(tmp_path_factory.mktemp("fmu") / "two.fmu", wheels=[0.0, 2.5], settings=ACCURATE)


def _drive(path, start, forces, n, dt):
    """Run an FMU with forces(t) -> list per contact; returns (t, outputs per contact (n, N))."""
    u = Unit(path=path, start=start)
    names_in = [k for k in u.vr if k.startswith("contact_force")] or ["contact_force"]
    names_in = sorted(names_in)
    outs = sorted(k for k in u.vr if k.startswith("rail_displacement"))
    try:
        f0 = forces(0.0)
        u.initialize(0.0, contact_position=0.0)
        vr_in = [u.vr[k] for k in names_in]
        vr_out = [u.vr[k] for k in outs]
        u.slave.setReal(vr_in, list(map(float, f0)))
        y = np.empty((n, len(outs)))
        t = dt * np.arange(1, n + 1)
        for k in range(n):
            u.slave.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
            u.slave.setReal(vr_in, list(map(float, forces(t[k]))))
            u.slave.setReal([u.vr["contact_position"]], [V * t[k]])
            y[k] = u.slave.getReal(vr_out)
        return t, y
    finally:
        u.free()


def test_fmu_cross_outputs_match_the_core(two_contacts, kv_track):
    """A harmonic force on one contact: the other contact's rail displacement is the core's cross
    envelope at the offset (+2.5 m: the forced wheel behind, -2.5 m: ahead) times the hold factor,
    and the forced contact's own output is the point envelope."""
    dt, f, F0 = ACCURATE["internal_step"], 315.0, 1e4
    w = 2 * math.pi * f
    n = int(round((ACCURATE["kernel_length"] + 0.03) / dt))
    rows = []
    for forced, other in ((0, 1), (1, 0)):
        def forces(t, forced=forced):
            F = [0.0, 0.0]
            F[forced] = F0 * math.cos(w * t)
            return F
        t, y = _drive(two_contacts, {}, forces, n, dt)
        last = slice(n - 300, None)
        x_forced = V * t[last] + (2.5 if forced == 1 else 0.0)
        xi = 2.5 if forced == 0 else -2.5
        carrier = np.exp(1j * w * t[last]) * F0 * hold(f, dt)
        cross = kv_track.moving_load(V, f, x_forced, n_harmonics=ACCURATE["kernel_harmonics"], offset=xi)
        point = kv_track.moving_load(V, f, x_forced, n_harmonics=ACCURATE["kernel_harmonics"])
        e_cross = np.abs(y[last, other] - (cross.rail * carrier).real).max() / np.abs(cross.rail * F0).max()
        e_point = np.abs(y[last, forced] - (point.rail * carrier).real).max() / np.abs(point.rail * F0).max()
        rows.append({"offset_m": xi, "cross_error": float(e_cross), "point_error": float(e_point),
                     "cross_over_point": float(np.abs(cross.rail).max() / np.abs(point.rail).max())})
        print(rows[-1])
        assert e_cross < FMU_CROSS_TOL and e_point < FMU_CROSS_TOL
    assert rows[0]["cross_over_point"] > 0.1  # at 315 Hz the wheel 2.5 m away sees a large part


def test_far_apart_contacts_are_the_single_contact_fmu():
    """Far limit in the FMU: as the second contact moves away (2.5, 20, 150 m), contact 1 answers
    more and more as a single-contact FMU to its own force, whatever the other force is."""
    dt = SMALL["internal_step"]
    n = 150
    rng = np.random.default_rng(3)
    F1 = 7e4 + 1e4 * rng.standard_normal(n + 1)
    F2 = 7e4 + 1e4 * rng.standard_normal(n + 1)
    forces2 = lambda t: [F1[int(round(t / dt))], F2[int(round(t / dt))]]  # noqa: E731
    forces1 = lambda t: [F1[int(round(t / dt))]]  # noqa: E731
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        single = write_fmu(Path(d) / "one.fmu", settings=SMALL)
        _, y1 = _drive(single, {}, forces1, n, dt)
        diffs = {}
        for xi in (2.5, 20.0, 150.0):
            far = write_fmu(Path(d) / f"far{xi:g}.fmu", wheels=[0.0, xi], settings=SMALL)
            _, y2 = _drive(far, {}, forces2, n, dt)
            diffs[xi] = float(np.abs(y2[:, 0] - y1[:, 0]).max() / np.abs(y1[:, 0]).max())
        # the other contact unloaded: contact 1 is the single-contact FMU bit for bit
        near = write_fmu(Path(d) / "near.fmu", wheels=[0.0, 2.5], settings=SMALL)
        _, y0 = _drive(near, {}, lambda t: [F1[int(round(t / dt))], 0.0], n, dt)
        assert np.array_equal(y0[:, 0], y1[:, 0])
    print(f"contact 1, coupled vs single: {diffs}")
    assert diffs[150.0] < FAR_TOL
    assert diffs[2.5] > 1e-2
    assert diffs[2.5] > diffs[20.0] > diffs[150.0]


def test_directional_derivatives_are_the_feedthrough_matrix(tmp_path):
    """d u_i / d F_j for all i, j against finite differences (the matrix the implicit coupling uses)."""
    path = write_fmu(tmp_path / "three.fmu", wheels=[0.0, 0.8, -1.6], settings=SMALL)
    u = Unit(path=path)
    try:
        u.initialize(0.0, contact_position=1.0)
        dt = SMALL["internal_step"]
        fin = [u.vr[f"contact_force[{i}]"] for i in (1, 2, 3)]
        outs = [u.vr[f"rail_displacement[{i}]"] for i in (1, 2, 3)]
        for k in range(40):
            u.step(k * dt, dt)
            u.slave.setReal(fin, [1e4 * math.cos(0.3 * k + i) for i in range(3)])
            u.slave.setReal([u.vr["contact_position"]], [1.0 + V * (k + 1) * dt])
        F = np.array(u.slave.getReal(fin))
        y0 = np.array(u.slave.getReal(outs))
        D = np.empty((3, 3))
        FD = np.empty((3, 3))
        for j in range(3):
            D[:, j] = u.slave.getDirectionalDerivative(outs, [fin[j]], [1.0])
            Fp = F.copy()
            Fp[j] += 10.0
            u.slave.setReal(fin, list(Fp))
            FD[:, j] = (np.array(u.slave.getReal(outs)) - y0) / 10.0
            u.slave.setReal(fin, list(F))
        np.testing.assert_allclose(D, FD, rtol=DERIVATIVE_TOL, atol=1e-18)
        assert np.all(np.diag(D) > 0)
        assert np.all(D[~np.eye(3, dtype=bool)] != 0.0)  # the contacts are coupled
    finally:
        u.free()


def test_multi_contact_state_round_trip_is_bit_for_bit(tmp_path):
    path = write_fmu(tmp_path / "two.fmu", wheels=[0.0, 2.5], settings=SMALL)
    u = Unit(path=path)
    try:
        u.initialize(0.0, contact_position=0.0)
        dt = SMALL["internal_step"]
        fin = [u.vr["contact_force[1]"], u.vr["contact_force[2]"]]
        outs = [u.vr[n] for n in ("rail_displacement[1]", "rail_displacement[2]", "pad_force[2]")]

        def steps(k0, k1):
            ys = []
            for k in range(k0, k1):
                u.slave.setReal(fin, [5e4 + 1e3 * k, 6e4 - 2e3 * math.sin(k)])
                u.slave.setReal([u.vr["contact_position"]], [V * k * dt])
                u.step(k * dt, dt)
                ys.append(u.slave.getReal(outs))
            return np.array(ys)

        steps(0, 30)
        s = u.slave.getFMUstate()
        a = steps(30, 60)
        u.slave.setFMUstate(s)
        b = steps(30, 60)
        blob = u.slave.serializeFMUstate(s)
        s2 = u.slave.deSerializeFMUstate(blob)
        u.slave.setFMUstate(s2)
        c = steps(30, 60)
        assert np.array_equal(a, b) and np.array_equal(a, c)
        u.slave.freeFMUstate(s)
        u.slave.freeFMUstate(s2)
    finally:
        u.free()


def test_bad_contact_layouts_are_refused(tmp_path):
    for wheels, field in (([0.0, 0.0], "wheels"), ([1.0, 2.0], "wheels"), ([0.0, float("nan")], "wheels"),
                          ([], "wheels"), ("0,2.5", "wheels")):
        with pytest.raises(ParameterError) as e:
            write_fmu(tmp_path / "bad.fmu", wheels=wheels)
        assert e.value.field == field
    assert not (tmp_path / "bad.fmu").exists()
    # at the FMI boundary: two contacts set on top of each other
    path = write_fmu(tmp_path / "two.fmu", wheels=[0.0, 2.5], settings=SMALL)
    u = Unit(path=path)
    try:
        u.slave.setupExperiment(startTime=0.0)
        u.set(**{"wheel_offset[2]": 0.0})
        u.slave.enterInitializationMode()
        with pytest.raises(Exception):
            u.slave.exitInitializationMode()
        assert any("wheel_offset[2]" in m and "1 mm apart" in m for m in u.errors()), u.errors()
    finally:
        u.free()


def test_a_single_contact_layout_is_the_packaged_fmu(tmp_path):
    from slabtrack.fmu import fmu_variables
    one = write_fmu(tmp_path / "one.fmu", wheels=[0.0])
    assert fmu_variables(one) == fmu_variables(packaged_fmu())


def test_slabtrack_fmu_wheels_writes_a_valid_multi_contact_fmu(tmp_path, capsys):
    from fmpy.validation import validate_fmu

    from slabtrack import cli
    from slabtrack.fmu import fmu_variables
    out = tmp_path / "car.fmu"
    rc = cli.main(["fmu", "--out", str(out), "--wheels", "0,-2.5,-17.5,-20", "--set", "initial_force=70000",
                   "--set", "internal_step=2e-4"])
    assert rc == 0 and validate_fmu(str(out)) == []
    v = fmu_variables(out)
    assert [float(v[f"wheel_offset[{i}]"]["start"]) for i in (2, 3, 4)] == [-2.5, -17.5, -20.0]
    assert all(float(v[f"initial_force[{i}]"]["start"]) == 7e4 for i in (1, 2, 3, 4))
    assert float(v["kernel_length"]["start"]) == 0.2  # the multi-contact default
    assert "contact_force" not in v and "contact_force[4]" in v
    assert cli.main(["fmu", "--out", str(tmp_path / "bad.fmu"), "--wheels", "0,x"]) != 0
    assert "--wheels" in capsys.readouterr().err
    assert not (tmp_path / "bad.fmu").exists()


# ----------------------------------------------------------------------------- the co-simulation
def hill_closed_form(veh, track, speed, f, r_hat, coupled: bool, M: int):
    """Contact forces of the linearized system at f + m v / L, m = -M..M (Hill's harmonic balance of
    the periodically time-varying track): block (m, k) of the matrix is
    delta_mk (A_w(f_m) + I / k_H) + T_mk with T_mk[i, j] = A_(m-k)(x_i - x_j; f_k) exp(2 pi i (m-k) x_j0 / L)
    for contacts of one rail (only i = j uncoupled): a force at f_k under wheel j answers under
    wheel i at f_k + n v / L through the harmonic n of the cross receptance. M = 0 is the plain
    receptance-matrix closed form. Returns F at f (m = 0)."""
    W = np.asarray(veh.static_loads)
    k_h = 1.5 * np.asarray(veh.hertz_constants) ** (2 / 3) * W ** (1 / 3)
    x0 = np.asarray(veh.contact_offsets)
    rails = np.asarray(veh.contact_rails)
    L = track.cell_length
    n_c = len(x0)
    nf = 2 * M + 1
    fk = f + speed / L * np.arange(-M, M + 1)
    H = max(2 * M, 1)
    pairs = [(i, j) for i in range(n_c) for j in range(n_c) if rails[i] == rails[j] and (coupled or i == j)]
    offsets = sorted({round(float(x0[i] - x0[j]), 9) for i, j in pairs})
    harm = {}
    for k in range(nf):
        for xi, m in zip(offsets, track.moving_load_offsets(speed, fk[k], [0.0], offsets, n_harmonics=H)):
            harm[(k, xi)] = m.harmonics
    Z = np.zeros((nf * n_c, nf * n_c), complex)
    for m in range(nf):
        Z[m * n_c:(m + 1) * n_c, m * n_c:(m + 1) * n_c] += veh.wheel_receptance([fk[m]])[0] + np.diag(1.0 / k_h)
        for k in range(nf):
            n = m - k
            for i, j in pairs:
                A = harm[(k, round(float(x0[i] - x0[j]), 9))]
                Z[m * n_c + i, k * n_c + j] += A[H + n] * np.exp(2j * np.pi * n * x0[j] / L)
    rhs = np.zeros(nf * n_c, complex)
    rhs[M * n_c:(M + 1) * n_c] = r_hat
    return np.linalg.solve(Z, rhs)[M * n_c:(M + 1) * n_c]


#: harmonics |m| <= HILL_ORDER of the speed / cell frequency in the harmonic balance: enough for
#: the fastener-passing sidebands (m = +-10) and their neighbours.
HILL_ORDER = 12


@pytest.mark.slow
def test_coupled_full_vehicle_matches_the_closed_form():
    """Full vehicle, one multi-contact FMU per rail, sine roughness of wavelength lambda (the same
    on both rails), smooth run subtracted: the contact forces at f = v / lambda against the closed
    form of the linearized contacts,
        (A_w + I / k_H + A_r) F = r,   r_i = -i a exp(2 pi i x_i0 / lambda),
    with A_w the vehicle's 8 x 8 receptance, k_H the linearized Hertz stiffness and A_r the track's
    cross receptances A_0(x_i - x_j) between contacts of one rail (zero between rails); and against
    its extension to the parametric sidebands (Hill's harmonic balance, hill_closed_form), which
    the coupled wheels need: at 208 Hz the sidebands fed back through the cross receptances move
    the forces by 3.4 % (docs/cosim.md, "Coupled wheels"). The uncoupled runs are checked alike
    with A_r diagonal."""
    from slabtrack.harness import DEFAULT_SPEED
    veh = load_vehicle("full")
    track = Track.default().kelvin_voigt_equivalent(F_REF)
    offsets = np.asarray(veh.contact_offsets)
    amplitude = 1e-6
    rows = []
    smooth = {cw: simulate(vehicle="full", roughness={"kind": "none"}, duration=0.45, plots=False, coupled_wheels=cw)
              for cw in (True, False)}
    cols = [f"contact_force_{i}" for i in range(8)]
    for wavelength in (0.4, 0.267):
        f = DEFAULT_SPEED / wavelength
        r_hat = -1j * amplitude * np.exp(2j * np.pi * offsets / wavelength)
        for cw in (True, False):
            run = simulate(vehicle="full", roughness={"kind": "sine", "amplitude": amplitude, "wavelength": wavelength},
                           duration=0.45, plots=False, coupled_wheels=cw)
            t = run["time"].to_numpy()
            keep = t >= 0.2
            dF = run[cols].to_numpy() - smooth[cw][cols].to_numpy()[:t.size]
            F_sim = np.array([_fit(t[keep], dF[keep, i], f) for i in range(8)])
            F_0 = hill_closed_form(veh, track, DEFAULT_SPEED, f, r_hat, cw, 0)
            F_h = hill_closed_form(veh, track, DEFAULT_SPEED, f, r_hat, cw, HILL_ORDER)
            e0 = float(np.abs(F_sim - F_0).max() / np.abs(F_0).max())
            eh = float(np.abs(F_sim - F_h).max() / np.abs(F_h).max())
            rows.append({"wavelength_m": wavelength, "freq_Hz": f, "coupled_wheels": cw,
                         "error_receptance_matrix": e0, "error_with_sidebands": eh,
                         "F_sim_N": np.abs(F_sim).tolist(), "F_closed_form_N": np.abs(F_h).tolist()})
            print(f"{f:.0f} Hz coupled={cw}: receptance matrix {e0:.2e}, with sidebands {eh:.2e}; "
                  f"|F| {np.abs(F_sim[::2]).round(1)} vs {np.abs(F_h[::2]).round(1)}")
            assert eh < CLOSED_FORM_TOL, rows[-1]
    # the coupling matters: coupled and uncoupled forces differ by far more than the tolerance
    for a, b in zip(rows[0::2], rows[1::2]):
        assert np.max(np.abs(np.array(a["F_closed_form_N"]) - b["F_closed_form_N"])) > 3 * CLOSED_FORM_TOL * max(a["F_closed_form_N"])
    DOCS.mkdir(parents=True, exist_ok=True)
    (DOCS / "multi_contact_closed_form.json").write_text(json.dumps(rows, indent=1) + "\n")


# ----------------------------------------------------------------------------- where it matters
@pytest.mark.slow
def test_where_the_coupling_matters_plots():
    """docs/validation/multi_contact_map.png: |A_0(xi)| / |A_0(0)| (the cell-averaged cross
    receptance over the point one) against frequency for the spacings of a car (2.5, 15, 17.5,
    20 m) at 0, 50 and 83.33 m/s; and multi_contact_spectra.png: the contact-force spectra of the
    full vehicle on the ISO 3095 roughness, coupled and uncoupled. The ratio is checked where the
    physics puts it: large at 2.5 m in the band of low decay, small below 100 Hz (8 dB/m)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    t = Track.default()
    freqs = np.geomspace(50, 3000, 40)
    spacings = (2.5, 15.0, 17.5, 20.0)
    speeds = (0.0, 50.0, V)
    ratio = {}
    for v in speeds:
        rows = [[m.harmonics[20] for m in t.moving_load_offsets(v, f, [0.0], (0.0,) + spacings, n_harmonics=20)]
                for f in freqs]
        for q, xi in enumerate(spacings):
            ratio[(v, xi)] = np.array([abs(r[q + 1]) / abs(r[0]) for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, v in zip(axes, speeds):
        for xi in spacings:
            ax.loglog(freqs, ratio[(v, xi)], label=f"{xi:g} m")
        ax.set_title(f"v = {v:g} m/s")
        ax.set_xlabel("frequency (Hz)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("|cross receptance| / |point receptance|")
    axes[0].legend(title="wheel spacing")
    fig.suptitle("Where the wheels feel each other through the rail (default track, cell-averaged, n = 0)")
    fig.tight_layout()
    DOCS.mkdir(parents=True, exist_ok=True)
    fig.savefig(DOCS / "multi_contact_map.png", dpi=110)
    plt.close(fig)
    band = (freqs > 250) & (freqs < 2000)
    assert ratio[(V, 2.5)][band].max() > 0.3
    assert ratio[(0.0, 2.5)][freqs < 80].max() < 0.2

    runs = {cw: simulate(vehicle="full", roughness="iso3095", duration=0.5, plots=False, coupled_wheels=cw)
            for cw in (False, True)}
    fig, ax = plt.subplots(figsize=(8, 4.5))
    levels = {}
    for cw, run in runs.items():
        tt = run["time"].to_numpy()
        F = run["contact_force_0"].to_numpy()
        fs = 1.0 / (tt[1] - tt[0])
        f, p = welch(F[tt > 0.1] - F[tt > 0.1].mean(), fs=fs, nperseg=int(0.1 * fs))
        ax.semilogy(f, p, label="coupled through the rail" if cw else "one FMU per wheel")
        levels[cw] = (f, p)
    ax.set_xlim(20, 3000)
    ax.set_xscale("log")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("PSD of the leading wheel's contact force (N^2/Hz)")
    ax.set_title("Full vehicle, 300 km/h, ISO 3095 roughness: the coupling through the rail")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(DOCS / "multi_contact_spectra.png", dpi=110)
    plt.close(fig)
    f, p0 = levels[False]
    _, p1 = levels[True]
    rows = []
    for lo, hi in ((20, 100), (100, 300), (300, 1000), (1000, 3000)):
        sel = (f >= lo) & (f < hi)
        rows.append({"band_Hz": [lo, hi], "level_change_dB": float(10 * np.log10(p1[sel].sum() / p0[sel].sum()))})
    print(rows)
    (DOCS / "multi_contact_spectra.json").write_text(json.dumps(rows, indent=1) + "\n")
    assert max(abs(r["level_change_dB"]) for r in rows) > 0.5  # the coupling shows in the spectra
