"""Independent finite-element reference model of a periodic railway track (test use only).

This module is deliberately *not* a Floquet / Fourier-transform model.  It discretises a
long but FINITE track with ordinary beam finite elements and

* solves the frequency-domain equations directly (one banded complex solve per frequency),
* integrates a moving harmonic load in time with the Newmark average-acceleration
  (trapezoidal) rule,

so that the product's infinite-periodic-structure results can be checked against a method
that shares none of its machinery (no Green's sums, no wavenumber integrals, no modes).
Only numpy and scipy are used.

Units and conventions (all SI)
------------------------------
Time dependence ``exp(+i*w*t)``; force and displacement positive DOWNWARD; lengths in m,
forces in N, receptances in m/N, stiffness N/m (pads, sleepers) or N/m^2 (layers, per metre
of track), dashpots N s/m or N s/m^2.  Global coordinate ``x`` starts at the left rail end;
cell ``j`` (``j = 0 .. n_cells-1``) occupies ``[j*L, (j+1)*L)``; the rail runs over
``[0, n_cells*L]`` and is free at both ends.

Equations
---------
Rail (Timoshenko; ``w`` deflection, ``psi`` cross-section rotation):

    rho*A*w_tt - kappa*G*A*(w'' - psi') = q(x, t)
    rho*I*psi_tt - E*I*psi'' - kappa*G*A*(w' - psi) = 0

Euler-Bernoulli (``params['rail']['model'] == 'euler'``): ``E*I*w'''' + rho*A*w_tt = q``
(no rotary inertia).  Frequency domain: ``E -> E*(1 + i*eta_r*sgn(w))`` and likewise ``G``.

Fastener k of cell j at ``x = j*L + a_k`` (``a_k = first_offset + k*spacing`` or
``fastener.positions[k]``): a spring ``k_p*(1 + i*eta_p*sgn(w)) + i*w*c_p`` between the rail
node and the support node at the same x.

Supports (``params['support']['type']``):

* ``"separate_slabs"`` (default): per cell one free-free Euler-Bernoulli slab over
  ``[j*L, j*L + L_s]``, ``EI_s = E_s*(1 + i*eta_s)*b*h^3/12``, ``m_s = rho_s*b*h``
  (b = ``width_half``, h = ``thickness``), on a Winkler layer ``k_w*(1 + i*eta_w) + i*w*c_w``
  per metre (consistent Winkler matrix).  Slabs are not connected.  ``L = L_s + gap``.
* ``"continuous_slab"``: one such slab beam over the whole track; ``L = per_slab*spacing``.
* ``"sleepers"``: a rigid mass ``M_sl`` per fastener on ``k_b*(1 + i*eta_b) + i*w*c_b`` to
  ground; ``L = per_slab*spacing``.  "Slab displacement" then means sleeper displacement.

Assembled frequency-domain equation (``sgn(w)`` on every loss factor, so H(-w) = conj H(w)):

    [ K_r(1+i eta_r) + K_p(1+i eta_p) + K_s(1+i eta_s) + K_w(1+i eta_w) + i w C - w^2 M ] u = f

Elements
--------
Rail (default ``rail_order=4``): a two-node Timoshenko element (nodal dofs w, psi) enriched
with hierarchical internal "bubble" dofs: w and psi each = linear nodal functions +
``P_k(2s-1) - P_{k-2}(2s-1)``, k = 2..p (zero at both nodes).  Consistent mass with
``rho*A`` and ``rho*I``.  Free of shear locking: the space contains the exact static
solutions (w cubic, psi quadratic), and condensing the bubbles statically reproduces the
exact-static-shape stiffness matrix exactly (tested).
``rail_order=None`` is the plain two-node exact-static-shape ("interdependent
interpolation") element.  It is provided but is NOT adequate here: its shear strain is
constant per element, so its dynamic error falls only like h^2 (pinned-pinned frequency
+0.23 % with 8 elements per 0.65 m bay; receptance errors up to 38 % near the 945 / 2572 Hz
stop-band edges with 8 per bay and still 3.7 % with 32 per bay).
Euler rail and slabs: Hermite cubic plus bubbles ``s^2 (1-s)^2 P_j(2s-1)`` up to polynomial
degree ``order`` (slab default 5; ``None`` or 3 = plain Hermite).
Frequency domain: the bubbles are eliminated exactly per frequency (dynamic condensation of
each complex element matrix) and the small banded nodal system is solved;
``solver="full"`` solves the full system and gives the same numbers (tested, 1e-13).

Chosen discretisation (default track; against a much finer reference, rail p=5 with 8
elements per bay and slab p=5 at spacing/16, 100 Hz - 5 kHz):

* rail p=4, ``rail_elements_per_span=4`` (h = 0.1625 m): max receptance error 3e-4 (over a
  fastener, mid-bay, inside a bay; incl. 950 Hz and 2600 Hz); halving h changes the
  2.6-5 kHz receptances by <= 3e-4 (test_mesh_convergence_at_5kHz);
* slab p=5, ``slab_element_length = spacing/4``: slab receptance error <= 2e-5 below 2 kHz,
  <= 4e-4 to 5 kHz at typical points, but up to 1e-2 at deep minima of the slab response
  (|H| ~ 1e-14 m/N, e.g. 4.6 kHz; measured in tests/python/test_fe_validation.py); effect on the
  rail < 1e-7;
* nodes exactly at fasteners, slab ends (rail and slab), ``extra_nodes`` and, in
  ``frequency_response``, at the load and response points (mesh rebuilt and cached; pass
  frequently used points as ``extra_nodes`` to avoid rebuilding, ~0.2 s each).

Track length and absorbing ends
-------------------------------
Absorbing ends (default when ``n_cells >= 16``): a graded viscous dashpot to ground,
``c(x) = absorber_damping * s^2`` (default 5e4 N s/m^2, s = 0..1 depth into the zone), under
the rail (and the continuous slab) over the last ``absorber_cells`` = 4 cells at each end.
Being viscous it also works in the time domain.  Keep load and response points out of it.
Max relative change of mid-track receptances (rail over a fastener, mid-bay, next slab's
first fastener; slab under the load), 50 Hz - 5 kHz, against a 121-cell track without
absorbers (worst just below the 945 Hz stop band):

    default track:         21 cells 1.7e-2 | 31 cells 1.5e-3 (no absorbers 9.1e-3) | 41 cells 1.6e-4
    pad loss factor 0.1:   21 cells 2.1e-2 | 31 cells 2.5e-3 (no absorbers 3.1e-2) | 41 cells 6.2e-4
    continuous slab / sleepers, 31 cells: 2.2e-3 / 2.4e-3 (rail); the continuous slab's own
    response under the load changes by up to 3.2e-2 (1.55 kHz) from 31 to 91 cells: use 61.

so the default 31 cells are adequate at the 2 % level with margin; use 41 for lighter
damping.  (A slab point at a slab end changes by up to 1 % *relative*, but only where its
magnitude is 1e-4 of its maximum.)  With viscous-only damping (time-domain cases) the rail
has almost no loss near the stop bands (~0.7-1.2 kHz, > 2.5 kHz) and end reflections there
are large, but at the load frequencies used (200 / 500 Hz) the 31-cell error is < 3e-3.

Moving load (time domain)
-------------------------
``M u_tt + C u_t + K u = N(x_c(t))^T r(t) exp(i*W_d*t)``, ``x_c = x_start + v*t``, r = sin^2
ramp.  Newmark average acceleration (beta = 1/4, gamma = 1/2; unconditionally stable, no
numerical damping) in its exactly equivalent three-term displacement form, with the real
SPD matrix ``K + 4/dt^2 M + 2/dt C`` Cholesky-factorised once (banded); the complex load is
carried as two real right-hand sides.  Only viscous damping: a non-zero loss factor used by
the support type raises ``ValueError``.  The load is distributed with the loaded element's
shape functions (consistent nodal forces) and the rail response at the load point is read
with the same shape functions plus (``local_correction=True``) the static clamped-element
deflection that the element space misses (exact clamped Timoshenko beam under a point load
minus its projection on the bubbles).  Without it a mid-element load reads too stiff by
~h/(4 kappa G A) for the two-node element (8e-11 m/N at h = 0.081 m) and by 1.2e-11 m/N
for the p=4 element (about 1e-3 of the 200 Hz receptance).

Pre-warping (``prewarp=True``, default): the trapezoidal rule maps a discrete frequency w_d
exactly onto the continuous frequency (2/dt) tan(w_d dt/2); driving the scheme at
``W_d = (2/dt) arctan(W dt/2)`` (and demodulating with W_d) removes the period-elongation
error at the carrier; side components keep an O((W dt)^2) relative error of their offset
from the carrier.  Default dt = 1/(64 * max(freq, 100 Hz)), also <= h_rail/(4 v).
Convergence at 50 m/s, default geometry, eta_eq = 0.25 dashpots, vs 192 steps per period
(max over 13 load positions in a cell):

    steps/period          16      32      64     64 without pre-warping
    500 Hz rail        2.6e-3  6.9e-4  1.5e-4    2.0e-3
    500 Hz slab*       1.2e-1  3.0e-2  6.8e-3    4.9e-2
    200 Hz rail        2.2e-3  5.2e-4  1.2e-4    3.2e-3
    200 Hz slab*       9.6e-3  2.4e-3  5.4e-4    5.2e-3
    (* slab under the load, error relative to its max over the cell)

Transients: from rest with a 0.05 s ramp the envelope settles to < 2e-4 within 0.1 s at
200 / 500 Hz for these dampings; default settle_time 0.15 s, 3 averaging cells; the
cell-to-cell spread (``info``) was < 1e-5.  Lighter damping needs a longer settle_time:
check the spread.  Run time of that case (31 cells, 15192 dofs, bandwidth 13): 500 Hz
17k steps ~22 s, 200 Hz 6.8k steps ~10 s (2-core machine shared with other jobs).
"""

from __future__ import annotations

import math
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["FETrack", "timoshenko_pinned_pinned_frequency"]

_SUPPORT_TYPES = ("separate_slabs", "continuous_slab", "sleepers")
_NODE_TOL = 1e-6          # m: points closer than this to an existing node are merged with it


# --------------------------------------------------------------------------------------
# element building blocks
# --------------------------------------------------------------------------------------
def _legendre_power(k):
    """Power-series coefficients (in s, lowest first) of P_k(2s - 1)."""
    c = np.zeros(k + 1)
    c[k] = 1.0
    return _compose_2s_minus_1(np.polynomial.legendre.leg2poly(c))


def _compose_2s_minus_1(c):
    """Coefficients of p(2s - 1) given those of p(t)."""
    out = np.zeros(len(c))
    base = np.array([1.0])
    lin = np.array([-1.0, 2.0])
    for ck in c:
        out[: len(base)] += ck * base
        base = np.polynomial.polynomial.polymul(base, lin)
    return out


def _pad(c, n):
    out = np.zeros(n)
    out[: len(c)] = c
    return out


class _Element:
    """One beam element type (length l, section, kind, order) on local s = x/l in [0, 1].

    DOF vector: [w1, psi1, w2, psi2, bubble_1, ..., bubble_nb]; psi is the section
    rotation (Timoshenko) or the slope w' (Euler).  Shape functions are stored as power
    series in s: Cw[i] (deflection of dof i), Cp[i] (rotation of dof i).

    kinds
      * Timoshenko, order None: two-node exact-static-shape ("interdependent interpolation")
        element, w cubic / psi quadratic coupled through g = 6EI/(kappa G A);
      * Timoshenko, order p >= 3: hierarchical p-element, w and psi each linear nodal
        functions + bubbles P_k(2s-1) - P_{k-2}(2s-1), k = 2..p (p - 1 each);
      * Euler, order None or 3: Hermite cubic; order p > 3 adds bubbles s^2 (1-s)^2 P_j(2s-1),
        j = 0..p-4.
    Every kind contains the exact static homogeneous solutions, so nodal values are exact
    in statics and the missed interior (clamped-element) deflection under a point load is
    known in closed form (``local_correction``)."""

    def __init__(self, l, EI, kGA, rhoA, rhoI, euler, order):
        self.l, self.EI, self.kGA, self.euler = l, EI, kGA, euler
        P = np.polynomial.polynomial
        if euler:
            p = 3 if order is None else int(order)
            if p < 3:
                raise ValueError("Euler element order must be >= 3")
            D = p + 1
            rows = [[1, 0, -3, 2], [0, l, -2 * l, l], [0, 0, 3, -2], [0, 0, -l, l]]
            s2 = np.array([0.0, 0.0, 1.0, -2.0, 1.0])        # s^2 (1-s)^2
            for j in range(p - 3):
                rows.append(P.polymul(s2, _legendre_power(j)))
            Cw = np.array([_pad(np.asarray(r, float), D) for r in rows])
            Cp = np.array([_pad(P.polyder(c) / l, D) for c in Cw])
        elif order is None:
            g = 6.0 * EI / kGA
            A = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, g],
                          [1.0, l, l * l, l ** 3], [0.0, 1.0, 2 * l, 3 * l * l + g]])
            Ci = np.linalg.inv(A)            # [a0..a3] (powers of x) = Ci @ d
            D = 4
            Cw = np.zeros((4, D))
            Cp = np.zeros((4, D))
            for i in range(4):
                a = Ci[:, i]
                Cw[i] = a * l ** np.arange(4)
                Cp[i, :3] = [a[1] + g * a[3], 2 * a[2] * l, 3 * a[3] * l * l]
        else:
            p = int(order)
            if p < 3:
                raise ValueError("Timoshenko p-element order must be >= 3 (None = two-node element)")
            D = p + 1
            nb = p - 1
            n = 4 + 2 * nb
            Cw = np.zeros((n, D))
            Cp = np.zeros((n, D))
            Cw[0, :2] = [1, -1]
            Cw[2, :2] = [0, 1]
            Cp[1, :2] = [1, -1]
            Cp[3, :2] = [0, 1]
            for k in range(2, p + 1):
                b = _legendre_power(k) - _pad(_legendre_power(k - 2), k + 1)
                Cw[4 + (k - 2), : k + 1] = b
                Cp[4 + nb + (k - 2), : k + 1] = b
        self.Cw, self.Cp = Cw, Cp
        self.ndof = Cw.shape[0]
        self.nb = self.ndof - 4
        # quadrature, exact for the products of degree <= 2*(D-1)
        xg, wg = np.polynomial.legendre.leggauss(D + 1)
        s = 0.5 * (xg + 1.0)
        wq = 0.5 * l * wg
        V = np.vander(s, D, increasing=True)               # (nq, D)
        dV = np.zeros_like(V)
        dV[:, 1:] = V[:, :-1] * np.arange(1, D)
        d2V = np.zeros_like(V)
        d2V[:, 2:] = V[:, :-2] * (np.arange(2, D) * np.arange(1, D - 1))
        W = V @ Cw.T                                        # w at quadrature points (nq, ndof)
        N = (W * wq[:, None]).T @ W
        if euler:
            B = d2V @ Cw.T / l ** 2
            K = EI * (B * wq[:, None]).T @ B
            M = rhoA * N
        else:
            Ps = V @ Cp.T
            dPs = dV @ Cp.T / l
            gam = dV @ Cw.T / l - Ps
            K = EI * (dPs * wq[:, None]).T @ dPs + kGA * (gam * wq[:, None]).T @ gam
            M = rhoA * N + rhoI * (Ps * wq[:, None]).T @ Ps
        self.K, self.M, self.N = 0.5 * (K + K.T), 0.5 * (M + M.T), 0.5 * (N + N.T)
        self._Kbb_inv = np.linalg.inv(self.K[4:, 4:]) if self.nb else None

    def w_row(self, x):
        """Deflection shape functions of all element dofs at local x (0..l)."""
        s = min(max(x / self.l, 0.0), 1.0)
        return self.Cw @ (s ** np.arange(self.Cw.shape[1]))

    def local_correction(self, a):
        """Static deflection at a missed by the element for a unit point load at a:
        exact clamped-clamped deflection minus its projection on the bubbles."""
        exact = _fixed_fixed_deflection(self.l, a, self.EI, self.kGA, self.euler)
        if self.nb:
            nb_ = self.w_row(a)[4:]
            exact -= float(nb_ @ self._Kbb_inv @ nb_)
        return exact


def _fixed_fixed_deflection(l, a, EI, kGA, euler):
    """Static deflection at the load point of a beam of length l clamped at both ends
    (w = psi = 0) under a unit downward point load at a.  This is the particular solution
    that the nodal (exact-static-shape) interpolation misses inside a loaded element."""
    if euler or a <= 0.0 or a >= l:
        b = l - a
        return a ** 3 * b ** 3 / (3.0 * EI * l ** 3) if 0.0 < a < l else 0.0
    g = 6.0 * EI / kGA
    # unknowns: segment 1 (x in [0, a]) coefficients c1[0..3], segment 2 (x in [a, l]) c2[0..3]
    def rw(x):
        return np.array([1.0, x, x * x, x ** 3])

    def rpsi(x):
        return np.array([0.0, 1.0, 2 * x, 3 * x * x + g])

    def rmom(x):  # psi'
        return np.array([0.0, 0.0, 2.0, 6.0 * x])

    Z = np.zeros(4)
    rows = [np.r_[rw(0.0), Z], np.r_[rpsi(0.0), Z], np.r_[Z, rw(l)], np.r_[Z, rpsi(l)],
            np.r_[rw(a), -rw(a)], np.r_[rpsi(a), -rpsi(a)], np.r_[rmom(a), -rmom(a)],
            np.r_[np.array([0, 0, 0, -1.0]), np.array([0, 0, 0, 1.0])]]
    rhs = np.zeros(8)
    # shear V = kGA (w' - psi) = -6 EI a3 ; V(a+) - V(a-) = -P  =>  a3_2 - a3_1 = P/(6 EI)
    rhs[7] = 1.0 / (6.0 * EI)
    c = np.linalg.solve(np.array(rows), rhs)
    return float(rw(a) @ c[:4])


def timoshenko_pinned_pinned_frequency(rail: dict, d: float) -> float:
    """Lower root (Hz) of m rho I w^4 - [(kGA rho I + m EI)(pi/d)^2 + m kGA] w^2
    + kGA EI (pi/d)^4 = 0 (PHYSICS_NOTES 3.2).  Used by the tests."""
    EI = rail["E"] * rail["I"]
    kGA = rail["kappa"] * rail["G"] * rail["A"]
    m = rail["rho"] * rail["A"]
    rI = rail["rho"] * rail["I"]
    q = math.pi / d
    a2, a1, a0 = m * rI, -((kGA * rI + m * EI) * q * q + m * kGA), kGA * EI * q ** 4
    w2 = (-a1 - math.sqrt(a1 * a1 - 4 * a2 * a0)) / (2 * a2)
    return math.sqrt(w2) / (2 * math.pi)


# --------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------
class _P:
    """Flat view of the nested parameter dict with the documented defaults."""

    def __init__(self, params):
        r = params["rail"]
        f = params["fastener"]
        sup = dict(params.get("support", {}))
        self.support_type = sup.get("type", "separate_slabs")
        if self.support_type not in _SUPPORT_TYPES:
            raise ValueError(f"unknown support.type {self.support_type!r}; use one of {_SUPPORT_TYPES}")
        self.euler = str(r.get("model", "timoshenko")).lower() in ("euler", "euler-bernoulli", "euler_bernoulli")
        if not self.euler and str(r.get("model", "timoshenko")).lower() != "timoshenko":
            raise ValueError(f"unknown rail.model {r.get('model')!r}")
        self.EI_r = r["E"] * r["I"]
        self.kGA = r.get("kappa", 0.4) * r.get("G", 0.0) * r["A"]    # unused for Euler
        if not self.euler and not self.kGA > 0:
            raise ValueError("Timoshenko rail needs G > 0 and kappa > 0")
        self.rhoA = r["rho"] * r["A"]
        self.rhoI = r["rho"] * r["I"]
        self.eta_r = r.get("loss_factor", 0.0)
        self.k_p = f["stiffness"]
        self.eta_p = f.get("loss_factor", 0.0)
        self.c_p = f.get("dashpot", 0.0)
        self.spacing = f.get("spacing")
        self.per_slab = int(f.get("per_slab", 1))
        if f.get("positions") is not None:
            self.offsets = np.asarray(f["positions"], dtype=float)
            self.per_slab = len(self.offsets)
            if self.spacing is None:
                self.spacing = float(np.mean(np.diff(self.offsets))) if len(self.offsets) > 1 else 0.65
        else:
            self.offsets = f["first_offset"] + f["spacing"] * np.arange(self.per_slab)
        if self.support_type == "separate_slabs":
            s = params["slab"]
            self.L_s = s["length"]
            self.L = s["length"] + s["gap"]
        else:
            self.L = self.per_slab * self.spacing
        if self.support_type in ("separate_slabs", "continuous_slab"):
            s = params["slab"]
            self.EI_s = s["E"] * s["width_half"] * s["thickness"] ** 3 / 12.0
            self.m_s = s["rho"] * s["width_half"] * s["thickness"]
            self.eta_s = s.get("loss_factor", 0.0)
            self.k_w = sup["stiffness_per_length"]
            self.eta_w = sup.get("loss_factor", 0.0)
            self.c_w = sup.get("dashpot_per_length", 0.0)
            if self.support_type == "separate_slabs":
                bad = (self.offsets < -_NODE_TOL) | (self.offsets > self.L_s + _NODE_TOL)
                if np.any(bad):
                    raise ValueError("a fastener lies outside its slab (in the gap)")
        else:
            sl = dict(params.get("sleeper", {}))
            self.M_sl = sl.get("mass", 150.0)
            self.k_b = sl.get("ballast_stiffness", 1e8)
            self.eta_b = sl.get("ballast_loss_factor", 1.0)
            self.c_b = sl.get("ballast_dashpot", 0.0)
        if np.any(self.offsets < 0) or np.any(self.offsets >= self.L):
            raise ValueError("fastener positions must lie in [0, L)")

    def loss_factors(self):
        d = {"rail.loss_factor": self.eta_r, "fastener.loss_factor": self.eta_p}
        if self.support_type == "sleepers":
            d["sleeper.ballast_loss_factor"] = self.eta_b
        else:
            d["slab.loss_factor"] = self.eta_s
            d["support.loss_factor"] = self.eta_w
        return d


def _subdivide(keys, hmax):
    """Sorted unique key points -> node array with every interval split into equal
    elements no longer than hmax."""
    out = [keys[0]]
    for a, b in zip(keys[:-1], keys[1:]):
        n = max(1, int(math.ceil((b - a) / hmax - 1e-9)))
        out.extend(a + (b - a) * np.arange(1, n + 1) / n)
    out = np.array(out)
    out[-1] = keys[-1]
    return out


def _unique_points(pts, tol=_NODE_TOL):
    pts = np.sort(np.asarray(pts, dtype=float))
    keep = np.r_[True, np.diff(pts) > tol]
    return pts[keep]


class _Beam:
    """A meshed beam: nodes x, one _Element per element, DOF offsets (unsorted numbering)."""

    def __init__(self, x, elements, node_off, bub_off):
        self.x = x
        self.elems = elements
        self.node_off = node_off
        self.bub_off = bub_off
        self.nb = elements[0].nb if elements else 0
        self.ndof = 2 * len(x) + self.nb * (len(x) - 1)
        self.x0, self.x1 = float(x[0]), float(x[-1])

    def element_dofs(self, i):
        n = self.node_off + 2 * i
        return np.r_[n, n + 1, n + 2, n + 3, self.bub_off + i * self.nb + np.arange(self.nb)].astype(int)

    def locate(self, x):
        """(element index, local coordinate) of the element containing x (right one at nodes)."""
        i = int(np.searchsorted(self.x, x, side="right") - 1)
        i = min(max(i, 0), len(self.x) - 2)
        return i, x - self.x[i]

    def node_index(self, x):
        i = int(np.argmin(np.abs(self.x - x)))
        return i if abs(self.x[i] - x) <= _NODE_TOL else None

    def dof_positions(self):
        xs = np.empty(self.ndof)
        kinds = np.empty(self.ndof)
        xs[: 2 * len(self.x)] = np.repeat(self.x, 2)
        kinds[: 2 * len(self.x)] = np.tile([0.0, 1.0], len(self.x))
        mid = 0.5 * (self.x[1:] + self.x[:-1])
        xs[2 * len(self.x):] = np.repeat(mid, self.nb)
        kinds[2 * len(self.x):] = 2.0
        return xs, kinds


# --------------------------------------------------------------------------------------
# the mesh (one discretisation)
# --------------------------------------------------------------------------------------
class _Mesh:
    # matrix categories; each is multiplied by a frequency coefficient (FETrack._coeffs)
    CATS = ("rail", "pad", "slab", "layer", "C", "M")

    def __init__(self, P: _P, n_cells, h_rail, h_slab, rail_order, slab_order, rail_points,
                 slab_points, absorber_cells, absorber_damping):
        self.P = P
        L = P.L
        self.length = n_cells * L
        self.n_cells = n_cells
        fast = (np.arange(n_cells)[:, None] * L + P.offsets[None, :]).ravel()
        self.fasteners = fast
        for x in rail_points:
            if not (-_NODE_TOL <= x <= self.length + _NODE_TOL):
                raise ValueError(f"rail point x = {x} m outside the track [0, {self.length}]")
        cache = {}

        def element(l, *args):
            key = (round(l, 12),) + args
            if key not in cache:
                cache[key] = _Element(l, *args)
            return cache[key]

        xs_all, kind_all, tag_all = [], [], []
        off = 0

        def make_beam(xn, props, kind_base, tag):
            nonlocal off
            els = [element(xn[i + 1] - xn[i], *props) for i in range(len(xn) - 1)]
            nb = els[0].nb
            beam = _Beam(xn, els, off, off + 2 * len(xn))
            xd, kd = beam.dof_positions()
            xs_all.append(xd)
            kind_all.append(kd + kind_base)
            tag_all.append(np.full(beam.ndof, tag, dtype=float))
            off += beam.ndof
            assert beam.ndof == 2 * len(xn) + nb * (len(xn) - 1)
            return beam

        # ---- rail ----
        ends = []           # slab ends are rail nodes too: aligned elements, narrower band
        if P.support_type == "separate_slabs":
            ends = (np.arange(n_cells)[:, None] * L + np.array([0.0, P.L_s])[None, :]).ravel()
        keys = _unique_points(np.clip([0.0, self.length, *fast, *ends, *rail_points], 0.0, self.length))
        xr = _subdivide(keys, h_rail)
        self.rail = make_beam(xr, (P.EI_r, P.kGA, P.rhoA, P.rhoI, P.euler, rail_order), 0.0, -1)
        self.xr = xr
        # ---- support ----
        self.slabs = []
        self.sleeper_x = None
        slab_props = (P.EI_s, 1.0, P.m_s, 0.0, True, slab_order) if P.support_type != "sleepers" else None
        if P.support_type == "separate_slabs":
            for j in range(n_cells):
                x0, x1 = j * L, j * L + P.L_s
                inside = [x for x in [*fast, *slab_points] if x0 - _NODE_TOL <= x <= x1 + _NODE_TOL]
                xn = _subdivide(_unique_points(np.clip([x0, x1, *inside], x0, x1)), h_slab)
                self.slabs.append(make_beam(xn, slab_props, 3.0, j))
            for x in slab_points:
                if self._slab_of(x) is None:
                    raise ValueError(f"slab point x = {x} m lies in a gap between slabs")
        elif P.support_type == "continuous_slab":
            xn = _subdivide(_unique_points(np.clip([0.0, self.length, *fast, *slab_points],
                                                   0.0, self.length)), h_slab)
            self.slabs.append(make_beam(xn, slab_props, 3.0, 0))
        else:
            self.sleeper_x = fast.copy()
            self.sleeper_off = off
            xs_all.append(fast.copy())
            kind_all.append(np.full(len(fast), 3.0))
            tag_all.append(np.zeros(len(fast)))
            off += len(fast)
            for x in slab_points:
                if np.min(np.abs(fast - x)) > 1e-4:
                    raise ValueError(f"slab (sleeper) point x = {x} m is not at a sleeper")
        ndof = off
        xs_all = np.concatenate(xs_all)
        order = np.lexsort((np.arange(ndof), np.concatenate(tag_all), np.concatenate(kind_all), xs_all))
        self.perm = np.empty(ndof, dtype=int)          # unsorted index -> solver index
        self.perm[order] = np.arange(ndof)
        self.ndof = ndof

        # ---- assembly (COO triplets per category, unsorted numbering) ----
        trip = {c: ([], [], []) for c in self.CATS}

        def add(cat, dofs, mat):
            dofs = np.asarray(dofs)
            r, c, v = trip[cat]
            r.append(np.repeat(dofs, len(dofs)))
            c.append(np.tile(dofs, len(dofs)))
            v.append(np.asarray(mat, dtype=float).ravel())

        la = absorber_cells * L
        self.absorber_length = la if absorber_damping > 0 else 0.0

        def c_abs(x):
            """graded absorber dashpot per length: c_max * s^2, s = depth into the zone."""
            if self.absorber_length <= 0:
                return 0.0
            s = max((la - x) / la, (x - (self.length - la)) / la, 0.0)
            return absorber_damping * s * s

        beam_recs = []          # (kind, element, dofs, distributed dashpot) for condensation
        point_recs = []         # (category, dofs, matrix): pads, sleepers
        rb = self.rail
        for i, el in enumerate(rb.elems):
            d = rb.element_dofs(i)
            add("rail", d, el.K)
            add("M", d, el.M)
            ca = c_abs(0.5 * (rb.x[i] + rb.x[i + 1]))
            if ca:
                add("C", d, ca * el.N)
            beam_recs.append(("rail", el, d, ca))
        ir = np.array([rb.node_index(x) for x in fast])
        rail_w = rb.node_off + 2 * ir
        if P.support_type == "sleepers":
            sup = self.sleeper_off + np.arange(len(fast))
            for dd in sup:
                for cat, val in (("M", P.M_sl), ("layer", P.k_b), ("C", P.c_b)):
                    if val:
                        add(cat, [dd], [[val]])
                        point_recs.append((cat, [dd], [[val]]))
        else:
            sup = np.empty(len(fast), dtype=int)
            for bm in self.slabs:
                for i, el in enumerate(bm.elems):
                    d = bm.element_dofs(i)
                    add("slab", d, el.K)
                    add("M", d, el.M)
                    add("layer", d, P.k_w * el.N)
                    cc = P.c_w
                    if P.support_type == "continuous_slab":
                        cc += c_abs(0.5 * (bm.x[i] + bm.x[i + 1]))
                    if cc:
                        add("C", d, cc * el.N)
                    beam_recs.append(("slab", el, d, cc))
                sel = np.nonzero((fast >= bm.x0 - _NODE_TOL) & (fast <= bm.x1 + _NODE_TOL))[0]
                for k in sel:
                    sup[k] = bm.node_off + 2 * bm.node_index(fast[k])
        kpad = np.array([[1.0, -1.0], [-1.0, 1.0]])
        for a, b in zip(rail_w, sup):
            add("pad", [a, b], P.k_p * kpad)
            point_recs.append(("pad", [a, b], P.k_p * kpad))
            if P.c_p:
                add("C", [a, b], P.c_p * kpad)
                point_recs.append(("C", [a, b], P.c_p * kpad))

        # ---- sparse + banded storage in solver numbering ----
        bw = 0
        self.sparse = {}
        for c in self.CATS:
            r, cc, v = trip[c]
            if r:
                r = self.perm[np.concatenate(r)]
                cc = self.perm[np.concatenate(cc)]
                v = np.concatenate(v)
                bw = max(bw, int(np.max(np.abs(r - cc))))
                self.sparse[c] = sp.csr_matrix((v, (r, cc)), shape=(ndof, ndof))
        self.bw = bw
        self.band_cats = [c for c in self.CATS if c in self.sparse]
        self.bands = np.zeros((len(self.band_cats), 2 * bw + 1, ndof))
        for k, c in enumerate(self.band_cats):
            coo = self.sparse[c].tocoo()
            np.add.at(self.bands[k], (bw + coo.row - coo.col, coo.col), coo.data)
        self._setup_condensed(order, beam_recs, point_recs)

    # ---------------- frequency domain: exact elimination of the element bubbles ----------------
    def _setup_condensed(self, order, beam_recs, point_recs):
        """Nodal system for the frequency domain.  Bubble dofs are internal to one element,
        so they are eliminated exactly per frequency (dynamic condensation of the complex
        element matrix); the result equals the full solve at the nodes (tested)."""
        nodal = np.zeros(self.ndof, dtype=bool)
        for bm in [self.rail, *self.slabs]:
            nodal[bm.node_off: bm.node_off + 2 * len(bm.x)] = True
        if self.sleeper_x is not None:
            nodal[self.sleeper_off: self.sleeper_off + len(self.sleeper_x)] = True
        sorted_nodal = order[nodal[order]]                # unsorted indices, in solver order
        self.nperm = np.full(self.ndof, -1)
        self.nperm[sorted_nodal] = np.arange(len(sorted_nodal))
        nn = len(sorted_nodal)
        self.n_nodal = nn
        groups = {}
        for kind, el, d, c in beam_recs:
            groups.setdefault((kind, id(el)), [el, kind, [], []])
            g = groups[(kind, id(el))]
            g[2].append(d)
            g[3].append(c)
        bw = 0
        self.cgroups = []
        for el, kind, ds, cs in groups.values():
            ds = np.array(ds)
            nd = self.nperm[ds[:, :4]]
            bw = max(bw, int(np.max(np.abs(nd[:, :, None] - nd[:, None, :]))))
            self.cgroups.append([el, kind, nd, np.array(cs, dtype=float)])
        prow, pcol, pval, pcat = [], [], [], []
        for cat, d, mat in point_recs:
            d = self.nperm[np.asarray(d)]
            prow.append(np.repeat(d, len(d)))
            pcol.append(np.tile(d, len(d)))
            pval.append(np.asarray(mat, float).ravel())
            pcat += [cat] * len(d) ** 2
        prow, pcol = np.concatenate(prow), np.concatenate(pcol)
        bw = max(bw, int(np.max(np.abs(prow - pcol))))
        self.nbw = bw
        width = 2 * bw + 1
        for g in self.cgroups:
            nd = g[2]
            r = np.repeat(nd, 4, axis=1).reshape(-1)       # row of entry (i, j): nd[i]
            c = np.tile(nd, (1, 4)).reshape(-1)
            g.append((bw + r - c) * nn + c)                # flat index in the (width, nn) band
        self.pflat = (bw + prow - pcol) * nn + pcol
        self.pval = np.concatenate(pval)
        self.pcat = np.array(pcat)
        self.nshape = (width, nn)

    def condensed_band(self, coeffs):
        """Complex banded nodal matrix (LAPACK layout) at one frequency."""
        size = self.nshape[0] * self.nshape[1]
        w_pt = self.pval * np.array([coeffs.get(c, 0.0) for c in self.pcat])
        re = np.bincount(self.pflat, weights=w_pt.real, minlength=size)
        im = np.bincount(self.pflat, weights=w_pt.imag, minlength=size)
        P = self.P
        for el, kind, nd, cs, flat in self.cgroups:
            if kind == "rail":
                Z0 = coeffs["rail"] * el.K + coeffs["M"] * el.M
            else:
                Z0 = coeffs["slab"] * el.K + coeffs["M"] * el.M + coeffs["layer"] * P.k_w * el.N
            Z = Z0[None, :, :] + (coeffs["C"] * cs)[:, None, None] * el.N[None, :, :]
            if el.nb:
                S = Z[:, :4, :4] - Z[:, :4, 4:] @ np.linalg.solve(Z[:, 4:, 4:], Z[:, 4:, :4])
            else:
                S = Z
            S = S.reshape(-1)
            re += np.bincount(flat, weights=S.real, minlength=size)
            im += np.bincount(flat, weights=S.imag, minlength=size)
        ab = np.empty(size, dtype=complex)
        ab.real = re
        ab.imag = im
        return ab.reshape(self.nshape)

    # ---------------- geometry helpers ----------------
    def _slab_of(self, x):
        for s in self.slabs:
            if s.x0 - _NODE_TOL <= x <= s.x1 + _NODE_TOL:
                return s
        return None

    def rail_row(self, x):
        """(solver dofs, shape-function values, element, local x) of the rail deflection at x."""
        i, xi = self.rail.locate(x)
        el = self.rail.elems[i]
        return self.perm[self.rail.element_dofs(i)], el.w_row(xi), el, xi

    def slab_row(self, x):
        """(solver dofs, values) of the slab / sleeper deflection at x, or None (gap / no sleeper)."""
        if self.sleeper_x is not None:
            k = int(np.argmin(np.abs(self.sleeper_x - x)))
            if abs(self.sleeper_x[k] - x) > 1e-4:
                return None
            return self.perm[[self.sleeper_off + k]], np.array([1.0])
        s = self._slab_of(x)
        if s is None:
            return None
        i, xi = s.locate(x)
        return self.perm[s.element_dofs(i)], s.elems[i].w_row(xi)

    def is_rail_node(self, x):
        return self.rail.node_index(x) is not None

    def is_slab_node(self, x):
        if self.sleeper_x is not None:
            return True
        s = self._slab_of(x)
        return s is None or s.node_index(x) is not None

    def band_matrix(self, coeffs):
        c = np.array([coeffs.get(k, 0.0) for k in self.band_cats], dtype=complex)
        flat = self.bands.reshape(len(self.band_cats), -1)
        ri = np.stack([c.real, c.imag]) @ flat            # real BLAS product, then combine
        ab = np.empty(flat.shape[1], dtype=complex)
        ab.real = ri[0]
        ab.imag = ri[1]
        return ab.reshape(self.bands.shape[1:])


# --------------------------------------------------------------------------------------
# public class
# --------------------------------------------------------------------------------------
class FETrack:
    """Finite FE track of ``n_cells`` periodic cells (see the module docstring)."""

    def __init__(self, params: dict, n_cells: int = 31, rail_elements_per_span: int = 4,
                 slab_element_length: float | None = None, extra_nodes=(), *,
                 rail_order: int | None = 4, slab_order: int = 5,
                 absorber_cells: int | None = None, absorber_damping: float = 5e4):
        """params: nested dict in the JSON format of default_track.json (all SI).  Builds a
        finite track of n_cells periodic cells; cell j occupies [j*L, (j+1)*L); the rail is
        free at both ends.  extra_nodes: rail x positions (m) that must be mesh nodes
        (frequency_response() adds its load/response points by itself).

        Discretisation: rail elements of length <= spacing/rail_elements_per_span, of
        polynomial order rail_order (hierarchical Timoshenko p-element, or Hermite+bubbles for
        the Euler rail; rail_order=None gives the plain two-node element: the exact-static-
        shape Timoshenko element, or the Hermite cubic); slab elements of length <=
        slab_element_length (default spacing/4), Euler order slab_order (3 = Hermite cubic).
        Absorbing ends: graded viscous dashpot to ground, c(x) = absorber_damping*s^2 (N s/m^2,
        s = 0..1 depth into the zone) under the rail (and a continuous slab) over the last
        absorber_cells cells at each end; absorber_cells=None means 4 if n_cells >= 16 else 0;
        0 or absorber_damping=0 switches them off."""
        self.params = params
        self.P = _P(params)
        self.n_cells = int(n_cells)
        self.cell_length = float(self.P.L)
        self.length = self.n_cells * self.cell_length
        sp_ = self.P.spacing if self.P.spacing else self.cell_length / max(self.P.per_slab, 1)
        self.h_rail = sp_ / int(rail_elements_per_span)
        self.h_slab = float(slab_element_length) if slab_element_length else sp_ / 4.0
        self.rail_order = rail_order
        self.slab_order = slab_order
        if absorber_cells is None:
            absorber_cells = 4 if self.n_cells >= 16 else 0
        if 2 * absorber_cells >= self.n_cells and absorber_cells > 0:
            raise ValueError("absorber_cells too large for n_cells")
        self.absorber_cells = int(absorber_cells)
        self.absorber_damping = float(absorber_damping)
        self._extra = tuple(float(x) for x in extra_nodes)
        self._meshes = {}
        self._base_key = None
        self.mesh = self._get_mesh(self._extra, ())

    # ------------------------------------------------------------------
    def _get_mesh(self, rail_pts, slab_pts):
        key = (tuple(sorted(set(np.round(rail_pts, 9).tolist()))),
               tuple(sorted(set(np.round(slab_pts, 9).tolist()))))
        if key not in self._meshes:
            if len(self._meshes) >= 8:                    # small cache; keep the base mesh
                victim = next(k for k in self._meshes if k != self._base_key)
                del self._meshes[victim]
            self._meshes[key] = _Mesh(self.P, self.n_cells, self.h_rail, self.h_slab,
                                      self.rail_order, self.slab_order, list(key[0]), list(key[1]),
                                      self.absorber_cells, self.absorber_damping)
            if self._base_key is None:
                self._base_key = key
        return self._meshes[key]

    @property
    def n_dof(self):
        return self.mesh.ndof

    @property
    def absorber_length(self):
        """Length (m) of each absorbing end zone (0 if none); keep response points outside."""
        return self.mesh.absorber_length

    def _coeffs(self, w):
        P = self.P
        sg = float(np.sign(w))
        c = {"rail": 1 + 1j * P.eta_r * sg, "pad": 1 + 1j * P.eta_p * sg, "C": 1j * w, "M": -w * w}
        if P.support_type == "sleepers":
            c["layer"] = 1 + 1j * P.eta_b * sg
        else:
            c["slab"] = 1 + 1j * P.eta_s * sg
            c["layer"] = 1 + 1j * P.eta_w * sg
        return c

    # ------------------------------------------------------------------
    def frequency_response(self, x_load: float, freqs, x_rail=(), x_slab=(), *, solver="condensed"):
        """Unit harmonic vertical force exp(i*w*t) (positive DOWN) on the rail at x_load (m,
        global coordinate). Returns (rail, slab): complex arrays (n_freq, n_points) of
        displacement amplitude (m/N, positive down) at rail points x_rail and at slab points
        x_slab (global x; slab points in a gap are not allowed for separate slabs; for
        sleepers they must be sleeper positions). Direct banded complex solve per frequency.
        Load and response points are made mesh nodes (the mesh is rebuilt with them if
        necessary and cached).  solver="condensed" (default) eliminates the element bubble
        dofs exactly per frequency and solves the nodal band system; solver="full" solves
        the full system (same result; kept as a check)."""
        return self._harmonic("rail", x_load, freqs, x_rail, x_slab, solver)

    def support_frequency_response(self, x_load: float, freqs, x_rail=(), x_slab=(), *,
                                   solver="condensed"):
        """As frequency_response, but the unit force acts on the slab (or the sleeper) at
        x_load.  With fastener.stiffness = 0 (and no fastener dashpot) this is the receptance
        of the support alone (e.g. one free-free slab on its layer)."""
        return self._harmonic("slab", x_load, freqs, x_rail, x_slab, solver)

    def _harmonic(self, load_on, x_load, freqs, x_rail, x_slab, solver):
        freqs = np.atleast_1d(np.asarray(freqs, dtype=float))
        x_rail = np.atleast_1d(np.asarray(x_rail, dtype=float))
        x_slab = np.atleast_1d(np.asarray(x_slab, dtype=float))
        x_load = float(x_load)
        rl, sl = ([x_load], []) if load_on == "rail" else ([], [x_load])
        m = self.mesh
        need = [x for x in [*rl, *x_rail] if not m.is_rail_node(x)] + \
               [x for x in [*sl, *x_slab] if not m.is_slab_node(x)]
        if need:        # remesh with all requested points as nodes
            m = self._get_mesh(self._extra + tuple(rl) + tuple(x_rail), tuple(sl) + tuple(x_slab))

        def rail_dof(x):
            return m.rail.node_off + 2 * m.rail.node_index(x)

        def slab_dof(x):
            if m.sleeper_x is not None:
                k = int(np.argmin(np.abs(m.sleeper_x - x)))
                if abs(m.sleeper_x[k] - x) > 1e-4:
                    raise ValueError(f"slab point x = {x} m is not at a sleeper")
                return m.sleeper_off + k
            bm = m._slab_of(x)
            if bm is None:
                raise ValueError(f"slab point x = {x} m lies in a gap between slabs")
            return bm.node_off + 2 * bm.node_index(x)

        rd = np.array([rail_dof(x) for x in x_rail], dtype=int)
        sd = np.array([slab_dof(x) for x in x_slab], dtype=int)
        ld = rail_dof(x_load) if load_on == "rail" else slab_dof(x_load)
        if solver == "condensed":
            perm, n, bw = m.nperm, m.n_nodal, m.nbw
        elif solver == "full":
            perm, n, bw = m.perm, m.ndof, m.bw
        else:
            raise ValueError("solver must be 'condensed' or 'full'")
        f = np.zeros(n, dtype=complex)
        f[perm[ld]] = 1.0
        rail = np.empty((len(freqs), len(x_rail)), dtype=complex)
        slab = np.empty((len(freqs), len(x_slab)), dtype=complex)
        for i, fr in enumerate(freqs):
            c = self._coeffs(2 * np.pi * fr)
            ab = m.condensed_band(c) if solver == "condensed" else m.band_matrix(c)
            u = sla.solve_banded((bw, bw), ab, f, overwrite_ab=True, check_finite=False)
            rail[i] = u[perm[rd]]
            slab[i] = u[perm[sd]]
        return rail, slab

    # ------------------------------------------------------------------
    def moving_load_envelope(self, speed, freq, positions_in_cell, dt=None, *, n_avg_cells=3,
                             settle_time=None, ramp_time=None, first_cell=None,
                             steps_per_period=None, prewarp=True, local_correction=True,
                             return_info=False, observer_offset=0.0):
        """Time-stepped (Newmark average acceleration) response to a unit complex load
        exp(i*W*t) moving at `speed` (m/s, > 0, in +x) along the rail, W = 2*pi*freq.

        Returns (rail, slab): the steady-state complex envelopes u(t)*exp(-i*W*t) (m/N) of the
        RAIL displacement at the load point and of the SLAB (sleeper) displacement directly
        under the load, as functions of the load position p within a cell
        (positions_in_cell, m from the cell start; slab = nan where no slab/sleeper is under
        the load), averaged over n_avg_cells consecutive cells in the middle of the track
        (or from cell `first_cell` on).

        The load starts at x_start = (first averaging cell start + min p) - speed*settle_time
        with zero initial conditions, its amplitude ramped up smoothly (sin^2) over
        ramp_time; the run ends when the load passes the last requested position.
        Defaults: dt = 1/(steps_per_period*max(freq, 100 Hz)) with steps_per_period = 64,
        also limited to (rail element length)/(4*speed); settle_time = 0.25 s; ramp_time =
        settle_time/2.  Only viscous damping: ValueError if any loss factor used by the
        support type is non-zero.

        local_correction: add to the shape-function interpolation of the rail response the
        static deflection of the loaded element clamped at its nodes that the element
        misses (exact-static-shape argument, see the module docstring).
        return_info=True returns (rail, slab, info) with per-cell envelopes, dt, steps, time.

        observer_offset xi (m, or a sequence of them): sample the rail (and the slab) at
        x_load + xi instead, moving with the load (the transfer response between two wheels xi
        apart; no local correction there, since the observer is not on the loaded element). For
        a sequence, rail and slab get a leading axis over the offsets."""
        t_wall = time.perf_counter()
        obs = np.atleast_1d(np.asarray(observer_offset, dtype=float))
        many_obs = np.ndim(observer_offset) > 0
        P = self.P
        bad = {k: v for k, v in P.loss_factors().items() if v != 0}
        if bad:
            raise ValueError(f"time-domain run allows viscous damping only; non-zero loss factors: {bad}")
        speed = float(speed)
        if not speed > 0:
            raise ValueError("speed must be > 0")
        W = 2 * np.pi * float(freq)
        p = np.atleast_1d(np.asarray(positions_in_cell, dtype=float))
        L = self.cell_length
        if np.any(p < 0) or np.any(p >= L):
            raise ValueError("positions_in_cell must lie in [0, cell_length)")
        m = self.mesh
        if steps_per_period is None:
            steps_per_period = 64
        if dt is None:
            dt = 1.0 / (steps_per_period * max(float(freq), 100.0))
            dt = min(dt, self.h_rail / (4 * speed))
        if settle_time is None:
            settle_time = 0.15
        if ramp_time is None:
            ramp_time = settle_time / 3.0
        if first_cell is None:
            first_cell = self.n_cells // 2 - n_avg_cells // 2
        cells = first_cell + np.arange(n_avg_cells)
        x_start = cells[0] * L + p.min() - speed * settle_time
        x_last = cells[-1] * L + p.max()
        if (min(x_start, x_start + obs.min()) < m.absorber_length
                or max(x_last, x_last + obs.max()) > self.length - m.absorber_length):
            raise ValueError("the load path leaves the track or enters an absorber: "
                             "use more cells, a shorter settle_time or fewer averaging cells")
        xt = (cells[:, None] * L + p[None, :]).ravel()      # targets and their times
        tt = (xt - x_start) / speed
        order = np.argsort(tt, kind="stable")
        n_steps = int(math.ceil(tt.max() / dt - 1e-9))

        # Newmark/trapezoidal maps a discrete frequency w_d onto the continuous frequency
        # (2/dt) tan(w_d dt/2) exactly (bilinear transform).  prewarp: drive the discrete system
        # at W_d = (2/dt) arctan(W dt/2), which the scheme maps exactly onto W (no period
        # elongation at the carrier), and demodulate with the same W_d.
        Wd = (2.0 / dt) * math.atan(0.5 * W * dt) if prewarp else W
        n = m.ndof
        bw = m.bw
        idx = {c: k for k, c in enumerate(m.band_cats)}
        Ksum = sum(m.bands[idx[c]] for c in ("rail", "pad", "slab", "layer") if c in idx)
        Mb = m.bands[idx["M"]]
        Cb = m.bands[idx["C"]] if "C" in idx else 0.0
        # Newmark average acceleration in its equivalent three-term (displacement) form
        #   Keff u[n+1] = (8/dt^2 M - 2K) u[n] - (4/dt^2 M - 2/dt C + K) u[n-1]
        #                 + F[n+1] + 2 F[n] + F[n-1],      Keff = 4/dt^2 M + 2/dt C + K,
        # with (4/dt^2 M - 2/dt C + K) u[n-1] = Keff u[n-1] - 4/dt C u[n-1], and Keff u[n-1] is
        # the right-hand side solved two steps earlier (kept, so K is applied only once per step).
        Keff = Ksum + (4.0 / dt ** 2) * Mb + (2.0 / dt) * Cb
        cb = sla.cholesky_banded(np.ascontiguousarray(Keff[: bw + 1]), lower=False, check_finite=False)
        Ksp = sum(m.sparse[c] for c in ("rail", "pad", "slab", "layer") if c in m.sparse)
        Csp = m.sparse.get("C", sp.csr_matrix((n, n)))
        S = sp.hstack([(8.0 / dt ** 2) * m.sparse["M"] - 2.0 * Ksp, (4.0 / dt) * Csp]).tocsr()
        buf = np.zeros((2 * n, 2))                # [u[n]; u[n-1]]
        R_hist = [np.zeros((n, 2)), np.zeros((n, 2))]   # right sides that gave u[n-1], u[n]
        G = np.zeros((n, 2))
        loads = [None, None]                      # (dofs, values) of F[n-1], F[n]
        res_r = np.full((len(obs), len(xt)), np.nan + 0j)
        res_s = np.full((len(obs), len(xt)), np.nan + 0j)
        k_next = 0
        for step in range(1, n_steps + 1):
            t = step * dt
            d, nw, _, _ = m.rail_row(x_start + speed * t)
            r = 1.0 if t >= ramp_time else math.sin(0.5 * math.pi * t / ramp_time) ** 2
            vals = np.outer(nw, [r * math.cos(Wd * t), r * math.sin(Wd * t)])
            G[d] += vals
            if loads[1] is not None:
                G[loads[1][0]] += 2.0 * loads[1][1]
            if loads[0] is not None:
                G[loads[0][0]] += loads[0][1]
            R = S @ buf
            R -= R_hist[0]
            R += G
            u = sla.cho_solve_banded((cb, False), R, check_finite=False)
            G[d] = 0.0
            for ld in loads:
                if ld is not None:
                    G[ld[0]] = 0.0
            loads = [loads[1], (d, vals)]
            R_hist = [R_hist[1], R]
            buf[n:] = buf[:n]
            buf[:n] = u
            t_prev = t - dt
            while k_next < len(order) and tt[order[k_next]] <= t + 1e-12:
                kk = order[k_next]
                th = (tt[kk] - t_prev) / dt
                x = xt[kk]
                e0 = np.exp(-1j * Wd * t_prev)
                e1 = np.exp(-1j * Wd * t)

                def env(dofs):
                    return ((1 - th) * e0 * (buf[n + dofs, 0] + 1j * buf[n + dofs, 1])
                            + th * e1 * (buf[dofs, 0] + 1j * buf[dofs, 1]))

                for io, xo in enumerate(obs):
                    dd, nw, el, xi = m.rail_row(x + xo)
                    val = nw @ env(dd)
                    if local_correction and xo == 0.0:
                        val += el.local_correction(xi)
                    res_r[io, kk] = val
                    row = m.slab_row(x + xo)
                    if row is not None:
                        res_s[io, kk] = row[1] @ env(row[0])
                k_next += 1
        res_r = res_r.reshape(len(obs), n_avg_cells, len(p))
        res_s = res_s.reshape(len(obs), n_avg_cells, len(p))
        if not many_obs:
            res_r, res_s = res_r[0], res_s[0]
        rail = res_r.mean(axis=-2)
        slab = res_s.mean(axis=-2)
        if return_info:
            info = {"rail_per_cell": res_r, "slab_per_cell": res_s, "dt": dt, "n_steps": n_steps,
                    "x_start": x_start, "cells": cells, "wall_time": time.perf_counter() - t_wall,
                    "n_dof": n, "bandwidth": bw}
            return rail, slab, info
        return rail, slab
