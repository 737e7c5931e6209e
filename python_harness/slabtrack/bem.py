"""2.5D exterior acoustic boundary element method for a uniform cross-section (numpy/scipy only).

Problem. A body of uniform cross-section, infinitely long in ``x``, vibrates with the normal
velocity ``v_n(s) exp(i (w t - kx x))`` (``s`` the arc length around the section in the
``y``-``z`` plane, ``z`` up). The time factor is ``exp(+i w t)``, the same as in the track
model (docs/theory.md section 1). The sound pressure is ``p(y, z) exp(i (w t - kx x))`` with
``p`` a solution of the 2D Helmholtz equation

    laplace_2d(p) + k_e**2 p = 0,        k_e**2 = k**2 - kx**2,    k = w / c,

outside the section, ``dp/dn = -i w rho v_n`` on it (``n`` the unit normal pointing out of the
body into the fluid) and outgoing at infinity. Only ``kx**2`` enters: the sign of ``kx`` does
not matter (the track model writes ``exp(i (w t + b x))``: there ``kx = -b``).

Regimes (see docs/bem.md for the derivations):

* ``|kx| < k``: ``k_e = sqrt(k**2 - kx**2) > 0``. Outgoing is ``exp(-i k_e r)``, so
  ``G(r) = -(i/4) H0^(2)(k_e r)`` (``laplace G + k_e**2 G = -delta``).
* ``|kx| > k``: ``k_e = -i kappa``, ``kappa = sqrt(kx**2 - k**2) > 0`` (the branch for which
  ``exp(-i k_e r) = exp(-kappa r)`` decays) and ``G(r) = K0(kappa r) / (2 pi)``: real.
  No power reaches the far field.
* ``k_e = 0`` (``|kx| = k``): the pressure of a body with a net volume flux diverges like
  ``ln k_e``, so there is no finite limit to take. ``k_e`` is nudged to the propagating side,
  ``k_e = KE_NUDGE / D`` (``D = Section.size``, the diagonal of the nodes' bounding box);
  ``Solution.ke_nudged`` says so. The power has a finite limit from the propagating side,
  which the nudge reproduces.

Boundary integral equation (direct, constant elements, collocation at the element midpoints,
where the boundary is smooth so that the jump coefficient is 1/2)::

    1/2 p(x) = int_S [ p(y) dG/dn_y(x, y) - G(x, y) q(y) ] ds_y,     q = dp/dn = -i w rho v_n.

It has spurious solutions at the interior Dirichlet eigenvalues of the section. The default
fix is CHIEF (``method="chief"``): the same integral with ``x`` inside the body equals 0; these
rows (``n_chief`` points, chosen pseudo-randomly with a fixed seed) are appended and the
overdetermined system is solved by least squares. ``method="burton-miller"`` adds
``alpha`` times the normal derivative of the equation (hypersingular part through Maue's
identity, exact for constant elements), ``alpha = -i / max(k_e, 1/D)``. ``method="none"`` solves the
plain equation (to show the spurious spikes). For evanescent ``k_e`` the plain equation is
uniquely solvable and is always used (it is real).

Rigid ground (``ground="rigid"``): the half-space Green's function
``G(x, y) + G(x, y')``, ``y'`` the mirror of ``y`` in ``z = 0``. The section must lie in
``z >= 0``; elements with both ends on ``z = 0`` (within ``GROUND_TOL * D``) belong to the
rigid plane: they are not unknowns, their ``vn`` is ignored and their surface pressure is NaN
(``Solution.active`` is False there).

Impedance ground (``ground=ImpedanceGround(beta)`` or ``ImpedanceGround.delany_bazley(sigma)``):
a locally reacting plane ``dp/dz = i k beta p`` at ``z = 0``, ``beta = rho c / Z_s`` the normalized
admittance (``Re beta >= 0``) and ``k = w / c`` the *3D* wavenumber, so that in the 2D problem at
``k_e`` the admittance is ``beta k / k_e``. The Green's function is ``G(x, y) + G(x, y') + P`` with
``P`` the line of complex images ``-2 k beta int_0^inf exp(-k beta s) G(...(Z - i s)...) ds``,
evaluated as its plane-wave integral on the steepest-descent path plus the surface-wave residue
(:class:`_PlaneKernel`; docs/bem.md section 5b). The rest (elements on the ground, open sections,
CHIEF, Burton-Miller, receivers) is as for the rigid ground; ``beta = 0`` gives the rigid numbers.
:func:`halfspace_greens_function` returns the Green's function itself.

Every bad input raises :class:`slabtrack.errors.ParameterError` naming the argument
(``"nodes"``, ``"freq"``, ``"kx"``, ``"ke"``, ``"vn"``, ``"receivers"``, ``"ground"``,
``"admittance"``, ``"flow_resistivity"``, ...).
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from numpy.polynomial.hermite import hermgauss
from numpy.polynomial.legendre import leggauss
from scipy import linalg, special

from .errors import ParameterError

__all__ = ["Section", "Solution", "KeTable", "tabulate", "greens_function", "halfspace_greens_function",
           "ImpedanceGround", "DELANY_BAZLEY_RANGE", "C_AIR", "RHO_AIR",
           "KE_NUDGE", "GROUND_TOL", "N_CHIEF", "CHIEF_SEED"]

#: Speed of sound, m/s (default of ``c``).
C_AIR = 343.0
#: Density of air, kg/m^3 (default of ``rho``).
RHO_AIR = 1.21
#: ``k_e D`` used when ``k_e`` is 0 (or below it): ``|kx| = k`` has no finite limit.
KE_NUDGE = 1e-8
#: Nodes with ``|z| <= GROUND_TOL * D`` are on the ground (``D = Section.size``).
GROUND_TOL = 1e-9
#: Elements shorter than ``LENGTH_TOL * D`` are refused as zero-length.
LENGTH_TOL = 1e-12
#: Default number of CHIEF points.
N_CHIEF = 16
#: Seed of the pseudo-random CHIEF candidate points (fixed: results are reproducible).
CHIEF_SEED = 20250611
#: Gauss-Legendre points on an element whose distance from the field point is >= its length.
GAUSS_FAR = 6
#: Gauss points on each of the two pieces of a near element (distance < length), cut at the
#: foot of the perpendicular from the field point, with a sinh transformation towards the foot.
GAUSS_NEAR = 16
#: Gauss points per panel for the regular part ``G + ln(r)/(2 pi)`` on each half of the self
#: element; the half ``[0, h]`` is cut into geometrically graded panels ``[h/4^(j+1), h/4^j]``
#: (``SELF_LEVELS`` of them plus ``[0, h/4^SELF_LEVELS]``), because the remainder still behaves
#: like ``r^2 ln r`` at ``r = 0``.
GAUSS_SELF = 8
SELF_LEVELS = 5
#: Field points per chunk in the vectorized quadrature (memory bound, not accuracy).
_CHUNK_ENTRIES = 500_000

_METHODS = ("chief", "burton-miller", "none")


def _gauss01(n: int):
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


_GL_FAR = _gauss01(GAUSS_FAR)
_GL_SINH = leggauss(GAUSS_NEAR)


def _sinh_rule(length, b, at_lo):
    """Points and weights (p, GAUSS_NEAR) on [0, length] (p pieces) for an integrand that is nearly
    singular at a distance ``b`` from the end 0 (``at_lo``) or ``length``.

    Sinh transformation of Gauss-Legendre: ``u = b sinh(mu (xi + 1)/2)`` with
    ``mu = asinh(length / b)``, ``xi`` the Gauss nodes on [-1, 1]; the density of points follows
    ``1 / sqrt(b^2 + u^2)``, which makes log and 1/r kernels smooth in ``xi``.
    """
    x, w = _GL_SINH
    mu = np.arcsinh(np.maximum(length, 0.0) / b)[:, None]
    arg = mu * 0.5 * (x[None, :] + 1.0)
    u = b[:, None] * np.sinh(arg)
    wt = b[:, None] * np.cosh(arg) * mu * 0.5 * w[None, :]
    if not at_lo:
        u = length[:, None] - u
    return u, wt


def _near_rule(X, A, T, L, dist, ii, jj):
    """Nodes (in [0, 1]) and weights for field points ii near elements jj: the element split at the
    foot of the perpendicular, a sinh rule graded towards it on each side."""
    foot = np.clip(np.einsum("pk,pk->p", X[ii] - A[jj], T[jj]) / L[jj], 0.0, 1.0)
    b = np.maximum(dist[ii, jj] / L[jj], 1e-14)                              # distance / length
    us, ws = [], []
    for lo, hi, at_lo in ((np.zeros_like(foot), foot, False), (foot, np.ones_like(foot), True)):
        u, w = _sinh_rule(hi - lo, b, at_lo)
        us.append(lo[:, None] + u)
        ws.append(w)
    return np.concatenate(us, axis=1), np.concatenate(ws, axis=1)


def _graded_self_rule():
    u, w = _gauss01(GAUSS_SELF)
    edges = np.concatenate([[0.0], 4.0 ** -np.arange(SELF_LEVELS, -1, -1)])
    lo, hi = edges[:-1, None], edges[1:, None]
    return (lo + (hi - lo) * u).ravel(), ((hi - lo) * w).ravel()


_GL_SELF = _graded_self_rule()


# ----------------------------------------------------------------------------- kernels


class _Kernel:
    """The 2D Green's function ``G(r)`` of ``laplace + k_e**2`` and its radial derivatives.

    ``g(r)`` returns ``(G, G')``; ``g2(r)`` returns ``G'' - G'/r``. Propagating (``k_e = k > 0``)::

        G = -(i/4) H0^(2)(k r),   G' = (i k/4) H1^(2)(k r),   G'' - G'/r = -(i k^2/4) H2^(2)(k r)

    evanescent (``k_e = -i kappa``)::

        G = K0(kappa r)/(2 pi),   G' = -kappa K1(kappa r)/(2 pi),   G'' - G'/r = kappa^2 K2(kappa r)/(2 pi)

    ``r`` in m; G in 1 (2D Green's function), G' in 1/m, G'' - G'/r in 1/m^2.
    """

    def __init__(self, ke: complex):
        ke = complex(ke)
        self.ke = ke
        self.propagating = ke.imag == 0.0
        if self.propagating:
            self.k = ke.real
            self.ke2 = self.k ** 2
            self.dtype = complex
        else:
            self.kappa = -ke.imag
            self.ke2 = -self.kappa ** 2
            self.dtype = float

    def g(self, r):
        if self.propagating:
            z = self.k * r
            j0, y0, j1, y1 = special.j0(z), special.y0(z), special.j1(z), special.y1(z)
            return -0.25 * y0 - 0.25j * j0, (0.25 * self.k) * (y1 + 1j * j1)
        z = self.kappa * r
        return special.k0(z) / (2 * np.pi), (-self.kappa / (2 * np.pi)) * special.k1(z)

    def g2(self, r):
        if self.propagating:
            z = self.k * r
            return (-0.25 * self.k ** 2) * (special.yn(2, z) + 1j * special.jv(2, z))
        z = self.kappa * r
        return (self.kappa ** 2 / (2 * np.pi)) * special.kn(2, z)


def greens_function(r, ke):
    """The free-field 2.5D Green's function ``G(r)`` used by the solver (1; r in m).

    ``ke`` real >= 0: ``-(i/4) H0^(2)(ke r)``; ``ke = -i kappa``: ``K0(kappa r) / (2 pi)``.
    Given for checks and for building exact fields; ``r`` any shape, > 0.
    """
    return _Kernel(_check_ke(ke)).g(np.asarray(r, float))[0]


# ----------------------------------------------------------------------------- impedance ground


#: Validity range of the Delany-Bazley model in ``X = rho f / sigma`` (Delany & Bazley 1970).
DELANY_BAZLEY_RANGE = (0.01, 1.0)
#: The correction ``P`` of the impedance plane is integrated on the steepest-descent path of its
#: plane-wave (Sommerfeld) integral, with ``a = |k_e| r'`` (``r'`` the distance to the image):
#: Gauss-Hermite with 16 nodes for ``a >= 8`` and 24 nodes for ``A_HERMITE <= a < 8``, below
#: ``A_HERMITE`` a trapezoid rule in ``y = asinh(t)`` with step ``TRAP_STEP`` out to
#: ``a sinh(y)^2 = TRAP_CUT``. Measured against adaptive references: <= 2e-8 (typically 1e-12;
#: the largest where the reference's own absolute tolerance shows). docs/bem.md section 5b.
A_HERMITE = 4.0
_HERMITE_RULES = ((8.0, 16), (A_HERMITE, 24))
TRAP_STEP = 0.18
TRAP_CUT = 40.0
#: ``P`` over an element: ``GAUSS_IMP_FAR`` Gauss points when the field point is at least
#: ``IMP_FAR_RATIO`` element lengths from the image element, ``GAUSS_FAR`` down to one length, the
#: near rule (sinh transformation, like the free-field kernel) closer.
GAUSS_IMP_FAR = 3
IMP_FAR_RATIO = 3.0
#: Points per chunk of the correction's quadrature (memory bound).
_IMP_CHUNK = 200_000

_GL_IMP_FAR = _gauss01(GAUSS_IMP_FAR)


class ImpedanceGround:
    """A locally reacting ground plane ``z = 0`` for :meth:`Section.solve` (``ground=...``).

    The plane has the normal specific acoustic impedance ``Z_s = p / v_n`` (``v_n`` the velocity
    into the ground), given by the normalized admittance ``beta = rho c / Z_s``. With the time
    factor ``exp(+i w t)`` the boundary condition is ``dp/dz = i k beta p`` at ``z = 0`` with
    ``k = w / c`` the *3D* wavenumber; in the 2.5D problem the admittance therefore acts with
    ``k beta`` (an effective 2D admittance ``beta k / k_e``), see docs/bem.md section 5b.

    * ``ImpedanceGround(beta)``: a constant complex ``beta`` with ``Re beta >= 0`` (passive: the
      ground absorbs ``|p|^2 Re(beta) / (2 rho c)`` per unit area). ``beta = 0`` is the rigid
      ground (the same numbers as ``ground="rigid"``), ``|beta| -> infinity`` a pressure-release
      plane. A purely reactive ``beta`` (``Re beta = 0``) is taken as the limit ``Re beta -> 0+``.
    * :meth:`delany_bazley`: a frequency-dependent ``beta`` from the flow resistivity.
    """

    def __init__(self, admittance):
        what = "a finite complex normalized admittance rho*c/Z_s with Re >= 0 (a passive ground)"
        if isinstance(admittance, bool) or not isinstance(admittance, numbers.Number):
            raise ParameterError("admittance", what, admittance)
        beta = complex(admittance)
        if not (math.isfinite(beta.real) and math.isfinite(beta.imag)) or beta.real < 0:
            raise ParameterError("admittance", what, admittance,
                                 note="Re < 0 would be an active ground" if beta.real < 0 else "")
        self.admittance = beta
        self.flow_resistivity = None
        self._warned = False

    @classmethod
    def delany_bazley(cls, flow_resistivity) -> "ImpedanceGround":
        """Semi-infinite porous ground of flow resistivity ``sigma`` (Pa s/m^2), taken as locally
        reacting with the Delany-Bazley characteristic impedance, written for ``exp(+i w t)``::

            Z_s / (rho c) = 1 + 0.0571 X**-0.754 - 0.087j X**-0.732,    X = rho f / sigma

        (the textbook ``+ 0.087j`` is for ``exp(-i w t)``; the minus sign here makes the
        ground stiffness-like, ``Im Z_s < 0``, and ``Re beta > 0``). The fit holds for
        ``0.01 < X < 1`` (:data:`DELANY_BAZLEY_RANGE`); outside it the formula is extrapolated and
        :meth:`admittance_at` warns once per ground object. Grass is about 2e5 Pa s/m^2.
        """
        what = "a finite flow resistivity > 0 in Pa s/m^2"
        if isinstance(flow_resistivity, bool) or not isinstance(flow_resistivity, numbers.Real):
            raise ParameterError("flow_resistivity", what, flow_resistivity)
        sigma = float(flow_resistivity)
        if not math.isfinite(sigma) or sigma <= 0:
            raise ParameterError("flow_resistivity", what, flow_resistivity)
        g = cls(0.0)
        g.admittance = None
        g.flow_resistivity = sigma
        return g

    def normalized_impedance_at(self, freq, rho=RHO_AIR) -> complex:
        """``Z_s / (rho c)`` at ``freq`` (Hz); infinite (``complex(inf)``) for ``beta = 0``."""
        beta = self.admittance_at(freq, rho)
        return complex(math.inf) if beta == 0 else 1.0 / beta

    def admittance_at(self, freq, rho=RHO_AIR) -> complex:
        """The normalized admittance ``beta = rho c / Z_s`` at ``freq`` (Hz) for air of density
        ``rho`` (kg/m^3; enters Delany-Bazley's ``X``)."""
        if self.flow_resistivity is None:
            return self.admittance
        freq = _positive("freq", freq, "Hz")
        rho = _positive("rho", rho, "kg/m^3")
        X = rho * freq / self.flow_resistivity
        lo, hi = DELANY_BAZLEY_RANGE
        if not (lo <= X <= hi) and not self._warned:
            self._warned = True
            warnings.warn(f"Delany-Bazley ground (flow resistivity {self.flow_resistivity:g} Pa s/m^2) used at "
                          f"X = rho f / sigma = {X:.3g}, outside its range {lo:g} < X < {hi:g} "
                          f"({lo * self.flow_resistivity / rho:.4g} to {hi * self.flow_resistivity / rho:.4g} Hz): "
                          "extrapolated", stacklevel=4)
        zn = 1.0 + 0.0571 * X ** -0.754 - 0.087j * X ** -0.732
        return 1.0 / zn

    def __repr__(self):
        if self.flow_resistivity is not None:
            return f"ImpedanceGround.delany_bazley(flow_resistivity={self.flow_resistivity:g})"
        return f"ImpedanceGround(admittance={self.admittance!r})"

    def _key(self):
        return ("db", self.flow_resistivity) if self.flow_resistivity is not None else ("beta", self.admittance)

    def __eq__(self, other):
        return isinstance(other, ImpedanceGround) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())


def _check_ground(ground):
    if ground is None or (isinstance(ground, str) and ground == "rigid") or isinstance(ground, ImpedanceGround):
        return ground
    raise ParameterError("ground", "None (free field), 'rigid' or a bem.ImpedanceGround", ground)


def _plane_kbeta(ground, freq, c, rho):
    """``k beta`` (rad/m) of the ground at ``freq``: None (free field), 0 (rigid) or complex."""
    if ground is None:
        return None
    if isinstance(ground, ImpedanceGround):
        beta = ground.admittance_at(freq, rho)
        if beta.real == 0.0 and beta.imag != 0.0:            # the limit Re beta -> 0+
            beta = complex(abs(beta.imag) * 1e-13, beta.imag)
        return (2 * np.pi * freq / c) * beta
    return 0.0


class _PlaneKernel:
    """The correction ``P(Y, Z)`` of a locally reacting plane to the rigid image Green's function.

    ``G_beta(x, x0) = G(|x - x0|) + G(|x - x0'|) + P(Y, Z)``, ``Y = y - y0``, ``Z = z + z0 > 0``,
    for ``laplace + k_e**2`` with ``dG/dz = i kb G`` on ``z = 0`` (``kb = k beta``, Re >= 0).
    Complex image line (docs/bem.md 5b)::

        P = -2 kb int_0^inf exp(-kb s) G(sqrt(Y^2 + (Z - i s)^2)) ds

    evaluated as its plane-wave integral on the steepest-descent path ``cos u = 1 - i eta t^2``
    (``eta = |k_e| / k_e``, ``u`` the angle from the image direction), with the surface-wave pole
    of the reflection coefficient added as a residue where the path deformation sweeps it and
    subtracted (Faddeeva function) where it lies near the path::

        P = exp(-i k_e r') (-kb eta / pi) int exp(-a t^2) dt / ((k_e cos(u - theta) + kb) S(t)) + residues

    ``a = |k_e| r'``, ``S = sin(u) / t``, ``theta = atan2(Y, Z)``. ``P_Y`` has the extra factor
    ``i k_e sin(u - theta)``; ``P_Z = i kb (P + 2 G(r'))`` (integration by parts in ``s``), the
    second derivatives follow from that and ``P_YY + P_ZZ = -k_e**2 P``.
    """

    def __init__(self, kern, kbeta):
        self.kern = kern
        self.ke = complex(kern.ke)
        self.kb = complex(kbeta)
        self.prop = kern.propagating
        self.eta = 1.0 if self.prop else 1j
        self.ake = abs(self.ke)
        self.b = self.kb / self.ke
        self.W0 = complex(np.arccos(complex(-self.b)))
        self.sinW0 = complex(np.sin(self.W0))
        self.cosW0 = -self.b

    def _sums(self, c, s, a, T, Wt, rule, limit):
        """Path sums (I, I_Y) for points with direction cosines c, s (m,). The rules are symmetric
        in t: T (m or 1, q) holds the nodes t >= 0 and Wt (m, q) the weight of each of +t and -t
        (halved at t = 0), including exp(-a t^2); the two halves are summed in closed form. A pole
        within reach of the rule ("hermite": ``|Im(sqrt(a) t_p)| < 2`` and ``|Re| < limit``;
        "trapezoid": ``|Im asinh(t_p)| < 1.2`` and ``|Re| < limit``) is subtracted and integrated
        exactly (Faddeeva function)."""
        ke, kb, eta = self.ke, self.kb, self.eta
        cc, ss = c[:, None], s[:, None]
        t2 = T * T
        # (k_e C + kb) S at +t and -t is A S +- B with B = k_e s t S^2; their product is S^2 Q.
        if self.prop:
            k = ke.real
            S2 = t2 + 2j
            S = np.sqrt(S2)
            one = 1.0 - 1j * t2
            A = (k * cc) * one + kb
            Q = A * A - ((k * ss) ** 2) * (t2 * S2)
            w = Wt / (S * Q)
            num_y = ((k * cc * ss) * t2) * S2 + (one * ss) * A
        else:
            kap = -ke.imag
            u = t2 + 2.0
            R = np.sqrt(u)                                    # S = i R, S^2 = -u
            one = 1.0 + t2
            A = (-1j * kap * cc) * one + kb
            Q = A * A - ((kap * ss) ** 2) * (t2 * u)
            w = (-1j * Wt) / (R * Q)
            num_y = (1j * kap * cc * ss) * (t2 * u) + (one * ss) * A
        I = 2.0 * np.sum(A * w, axis=1)
        Iy = (-2j * ke) * np.sum(num_y * w, axis=1)
        if abs(self.sinW0) < 1e-3:                            # a double pole, far from the path (b ~ 1)
            return I, Iy
        cW, sW = self.cosW0, self.sinW0
        for sgn in (1.0, -1.0):
            cos_up = c * cW - sgn * s * sW                    # u_p = theta + sgn W0
            sin_up = s * cW + sgn * c * sW
            tp2 = (1.0 - cos_up) / (1j * eta)
            with np.errstate(invalid="ignore", divide="ignore"):
                Sp = eta * np.sqrt(tp2 + 2j / eta)
                tp = sin_up / Sp
                onep = 1.0 - 1j * eta * tp2
                ok = np.abs(onep * c + sin_up * s + self.b) <= 1e-6 * (1.0 + abs(self.b))
                q = np.sqrt(a) * tp if rule == "hermite" else np.arcsinh(tp)
                lim_im = 2.0 if rule == "hermite" else 1.2
                near = ok & (np.abs(q.imag) < lim_im) & (np.abs(q.real) < limit)
            if not np.any(near):
                continue
            i = np.nonzero(near)[0]
            tpi, Spi = tp[i], Sp[i]
            dS = (eta * eta) * tpi / Spi
            dC = -2j * eta * tpi * c[i] + (Spi + tpi * dS) * s[i]
            rho = 1.0 / (ke * dC * Spi)
            Swp = tpi * Spi * c[i] - onep[i] * s[i]
            Ti = T[i] if T.shape[0] > 1 else T
            corr = np.sum(Wt[i] * (2.0 * tpi[:, None]) / (Ti * Ti - (tpi * tpi)[:, None]), axis=1)
            z = np.sqrt(a[i]) * tpi
            up_half = z.imag >= 0
            F = np.where(up_half, 1j * np.pi, -1j * np.pi) * special.wofz(np.where(up_half, z, -z))
            I[i] += rho * (F - corr)
            Iy[i] += (1j * ke) * Swp * rho * (F - corr)
        return I, Iy

    def _residues(self, theta, c, s, r):
        """Surface-wave residues (res, res_Y) where the steepest-descent deformation sweeps the pole
        ``u_p = theta + sgn W0 + 2 pi n`` (``Im u_p = sgn Im W0`` is the same for every point)."""
        m = len(theta)
        res = np.zeros(m, complex)
        resy = np.zeros(m, complex)
        for sgn in (1.0, -1.0):
            vp = sgn * self.W0.imag
            if vp == 0.0:
                continue
            if self.prop:
                xs = math.copysign(math.acos(1.0 / math.cosh(min(abs(vp), 700.0))), vp)
                xg = theta + math.copysign(np.pi / 2, vp)
            else:
                xs, xg = 0.0, theta
            wind = np.zeros(m, int)
            for n in (-1, 0, 1):
                xp = theta + sgn * self.W0.real + 2 * np.pi * n
                wind += np.where((xs < xp) & (xp < xg), 1, 0) - np.where((xg < xp) & (xp < xs), 1, 0)
            if np.any(wind):
                i = np.nonzero(wind)[0]
                cos_up = c[i] * self.cosW0 - sgn * s[i] * self.sinW0
                e = self.b * np.exp(-1j * self.ke * r[i] * cos_up)
                res[i] += wind[i] * e / (sgn * self.sinW0)
                resy[i] += wind[i] * (1j * self.ke) * e
        return res, resy

    def eval(self, Y, Z, order=1):
        """``{"P", "PY", "PZ"}`` (and ``"PYY", "PYZ", "PZZ"`` with order 2) at (Y, Z), Z > 0."""
        shape = np.shape(Y)
        Y = np.asarray(Y, float).ravel()
        Z = np.asarray(Z, float).ravel()
        m = len(Y)
        r = np.maximum(np.hypot(Y, Z), 1e-300)
        c, s = Z / r, Y / r
        a = self.ake * r
        I = np.zeros(m, complex)
        Iy = np.zeros(m, complex)
        todo = np.ones(m, bool)
        for a_lo, n in _HERMITE_RULES:
            sel = todo & (a >= a_lo)
            todo &= ~sel
            if not np.any(sel):
                continue
            x, w = _hermite(n)
            x, w = x[n // 2:], w[n // 2:]                         # t >= 0 (n even)
            xmax = x[-1] + 4.0
            for i in _chunks(np.nonzero(sel)[0], _IMP_CHUNK // n):
                sa = 1.0 / np.sqrt(a[i])[:, None]
                T = x[None, :] * sa
                Wt = w[None, :] * sa
                I[i], Iy[i] = self._sums(c[i], s[i], a[i], T, Wt, "hermite", xmax)
        if np.any(todo):
            idx = np.nonzero(todo)[0]
            yt = np.arcsinh(np.sqrt(TRAP_CUT / np.maximum(a[idx], 1e-300)))
            nb = np.ceil(yt / (4 * TRAP_STEP)).astype(int)          # y range in units of 4 steps
            for nbv in np.unique(nb):
                grp = idx[nb == nbv]
                yv = TRAP_STEP * np.arange(0, 4 * nbv + 1)                 # y >= 0, the other half by symmetry
                T = np.sinh(yv)[None, :]
                ch = TRAP_STEP * np.cosh(yv)[None, :]
                ch[0, 0] *= 0.5
                ymax = yv[-1] + 1.0
                for i in _chunks(grp, max(1, _IMP_CHUNK // len(yv))):
                    Wt = ch * np.exp(-a[i, None] * (T * T))
                    I[i], Iy[i] = self._sums(c[i], s[i], a[i], T, Wt, "trapezoid", ymax)
        res, resy = self._residues(np.arctan2(Y, Z), c, s, r)
        pref = (-self.kb * self.eta / np.pi) * np.exp(-1j * self.ke * r)
        out = {"P": pref * I + res, "PY": pref * Iy + resy}
        G, g1 = self.kern.g(r)
        ikb = 1j * self.kb
        out["PZ"] = ikb * (out["P"] + 2.0 * G)
        if order >= 2:
            out["PYZ"] = ikb * (out["PY"] + 2.0 * g1 * Y / r)
            out["PZZ"] = ikb * (out["PZ"] + 2.0 * g1 * Z / r)
            out["PYY"] = -self.kern.ke2 * out["P"] - out["PZZ"]
        return {k: v.reshape(shape) for k, v in out.items()}


def _chunks(idx, size):
    size = max(1, int(size))
    for s0 in range(0, len(idx), size):
        yield idx[s0:s0 + size]


_HERMITE_CACHE = {}


def _hermite(n):
    if n not in _HERMITE_CACHE:
        _HERMITE_CACHE[n] = hermgauss(n)
    return _HERMITE_CACHE[n]


def halfspace_greens_function(points, source, freq, ke, ground, *, c=C_AIR, rho=RHO_AIR, grad=False):
    """The half-space Green's function ``G_beta(x, x0)`` the solver uses (1), at ``points`` (m, 2)
    for the line source at ``source`` ([y, z], m; both in z >= 0, not on the ground together).

    ``ground``: ``"rigid"`` (``G(|x - x0|) + G(|x - x0'|)``) or an :class:`ImpedanceGround`
    (plus the correction ``P``; ``k = 2 pi freq / c`` and ``rho`` enter through ``k beta``);
    ``ke`` as :meth:`Section.solve_ke`. With ``grad`` also ``grad_x G`` (m, 2) in 1/m. For checks
    and for building exact fields."""
    ke = _check_ke(ke)
    freq = _positive("freq", freq, "Hz")
    c = _positive("c", c, "m/s")
    rho = _positive("rho", rho, "kg/m^3")
    ground = _check_ground(ground)
    if ground is None:
        raise ParameterError("ground", "'rigid' or a bem.ImpedanceGround (use greens_function for the free field)",
                             ground)
    X = _as_points(points, "points", "an (m, 2) array of finite [y, z] points in m")
    x0 = _point(source, "source")
    if np.any(X[:, 1] < 0) or x0[1] < 0:
        raise ParameterError("points", "points and source in z >= 0", points)
    kern = _Kernel(ke)
    out, gout = np.zeros(len(X), complex), np.zeros((len(X), 2), complex)
    for src in (x0, x0 * np.array([1.0, -1.0])):
        R = X - src
        r = np.hypot(R[:, 0], R[:, 1])
        G, g1 = kern.g(r)
        out += G
        gout += (g1 / r)[:, None] * R
    kb = _plane_kbeta(ground, freq, c, rho)
    if kb != 0:
        Y, Z = X[:, 0] - x0[0], X[:, 1] + x0[1]
        if np.any(Z <= 0):
            raise ParameterError("points", "points that are not on the ground together with the source", points)
        d = _PlaneKernel(kern, kb).eval(Y, Z, order=1)
        out += d["P"]
        gout += np.stack([d["PY"], d["PZ"]], axis=1)
    return (out, gout) if grad else out


def _impedance_integrals(pk, X, A, B, *, NX=None, grad=False, hyper=False):
    """Element integrals of the plane correction ``P`` over the *image* segments A[j] -> B[j]
    (mirrored and reversed elements, so that their normal is the mirrored normal ``n'``) at the
    points X. ``P`` depends on ``x - y'`` = (Y, Z); ``dP/dn_y = -n'.grad P``. Same keys as
    :func:`_integrals` (``H`` by direct quadrature of ``-n_x . Hess(P) . n'``: P is smooth)."""
    m, n = len(X), len(A)
    E = B - A
    L = np.hypot(E[:, 0], E[:, 1])
    T = E / L[:, None]
    N = np.stack([T[:, 1], -T[:, 0]], axis=1)
    keys = ["S", "D"] + (["Kp"] if NX is not None else []) + (["H"] if hyper else [])
    out = {k: np.zeros((m, n), complex) for k in keys}
    if grad:
        out["gS"] = np.zeros((m, n, 2), complex)
        out["gD"] = np.zeros((m, n, 2), complex)
    if m == 0 or n == 0:
        return out
    order = 2 if (grad or hyper) else 1
    dist = _segment_distance(X, A, B)
    ratio = dist / L[None, :]

    def accumulate(ii, jj, Y, W):
        """Y (p, q, 2) quadrature points, W (p, q) weights for the pairs (ii, jj)."""
        R = X[ii][:, None, :] - Y
        d = pk.eval(R[..., 0], R[..., 1], order)
        nn = N[jj][:, None, :]
        dn = -(d["PY"] * nn[..., 0] + d["PZ"] * nn[..., 1])        # dP/dn_y
        res = {"S": np.sum(W * d["P"], axis=1), "D": np.sum(W * dn, axis=1)}
        if NX is not None:
            nx = NX[ii][:, None, :]
            res["Kp"] = np.sum(W * (d["PY"] * nx[..., 0] + d["PZ"] * nx[..., 1]), axis=1)
        if order == 2:
            hy = -(d["PYY"] * nn[..., 0] + d["PYZ"] * nn[..., 1])   # d/dY of dP/dn_y
            hz = -(d["PYZ"] * nn[..., 0] + d["PZZ"] * nn[..., 1])   # d/dZ of dP/dn_y
            if hyper:
                res["H"] = np.sum(W * (hy * nx[..., 0] + hz * nx[..., 1]), axis=1)
            if grad:
                res["gS"] = np.stack([np.sum(W * d["PY"], axis=1), np.sum(W * d["PZ"], axis=1)], axis=-1)
                res["gD"] = np.stack([np.sum(W * hy, axis=1), np.sum(W * hz, axis=1)], axis=-1)
        for k, v in res.items():
            out[k][ii, jj] = v

    for lo, hi, rule in ((IMP_FAR_RATIO, np.inf, _GL_IMP_FAR), (1.0, IMP_FAR_RATIO, _GL_FAR)):
        ii, jj = np.nonzero((ratio >= lo) & (ratio < hi))
        u, w = rule
        step = max(1, _IMP_CHUNK // len(u))
        for s0 in range(0, len(ii), step):
            a_, b_ = ii[s0:s0 + step], jj[s0:s0 + step]
            Y = A[b_][:, None, :] + u[None, :, None] * E[b_][:, None, :]
            accumulate(a_, b_, Y, w[None, :] * L[b_][:, None])
    ii, jj = np.nonzero(ratio < 1.0)
    if len(ii):
        us, ws = _near_rule(X, A, T, L, dist, ii, jj)
        step = max(1, _IMP_CHUNK // us.shape[1])
        for s0 in range(0, len(ii), step):
            sl = slice(s0, s0 + step)
            Y = A[jj[sl], None, :] + us[sl, :, None] * E[jj[sl], None, :]
            accumulate(ii[sl], jj[sl], Y, ws[sl] * L[jj[sl], None])
    return out


# ----------------------------------------------------------------------------- geometry helpers


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _segment_distance(X, A, B):
    """Distance (m, n) from the points X (m, 2) to the segments A[j]-B[j] (n, 2)."""
    AB = B - A
    L2 = np.einsum("ij,ij->i", AB, AB)
    out = np.empty((len(X), len(A)))
    step = max(1, _CHUNK_ENTRIES // max(1, len(A)))
    for s0 in range(0, len(X), step):
        AX = X[s0:s0 + step, None, :] - A[None, :, :]
        t = np.clip(np.einsum("mnk,nk->mn", AX, AB) / L2, 0.0, 1.0)
        D = AX - t[..., None] * AB[None]
        out[s0:s0 + step] = np.sqrt(np.einsum("mnk,mnk->mn", D, D))
    return out


def _min_segment_distance(X, A, B):
    """Distance (m,) from each point X (m, 2) to the nearest of the segments A[j]-B[j]."""
    step = max(1, _CHUNK_ENTRIES // max(1, len(A)))
    return np.concatenate([_segment_distance(X[s0:s0 + step], A, B).min(axis=1)
                           for s0 in range(0, len(X), step)]) if len(X) else np.zeros(0)


def _points_in_polygon(P, V):
    """Even-odd rule: which points P (m, 2) are strictly inside the closed polygon V (N, 2)."""
    inside = np.zeros(len(P), bool)
    V2 = np.roll(V, -1, axis=0)
    for start in range(0, len(P), 4096):
        p = P[start:start + 4096]
        y, z = p[:, 0:1], p[:, 1:2]
        y1, z1, y2, z2 = V[None, :, 0], V[None, :, 1], V2[None, :, 0], V2[None, :, 1]
        straddle = (z1 > z) != (z2 > z)
        with np.errstate(divide="ignore", invalid="ignore"):
            y_cross = y1 + (z - z1) * (y2 - y1) / (z2 - z1)
        inside[start:start + 4096] = (np.count_nonzero(straddle & (y < y_cross), axis=1) % 2) == 1
    return inside


def _self_intersection(V, tol, size):
    """Index pair (i, j) of two edges of the closed polygon V that meet other than at a shared
    end (or fold back on each other), or None. ``tol`` relative, ``size`` the length scale (m)."""
    n = len(V)
    A, B = V, np.roll(V, -1, axis=0)
    E = B - A
    L = np.hypot(E[:, 0], E[:, 1])
    # adjacent edges folding back onto each other
    En = np.roll(E, -1, axis=0)
    fold = (np.abs(_cross(E, En)) <= tol * L * np.roll(L, -1)) & (np.einsum("ij,ij->i", E, En) < 0)
    if np.any(fold):
        i = int(np.argmax(fold))
        return i, (i + 1) % n
    idx = np.arange(n)
    for start in range(0, n, 256):
        i = idx[start:start + 256, None]
        j = idx[None, :]
        valid = (j > i + 1) & ~((i == 0) & (j == n - 1))
        if not np.any(valid):
            continue
        Ai, Bi, Ei = A[i[:, 0]][:, None], B[i[:, 0]][:, None], E[i[:, 0]][:, None]
        Aj, Bj, Ej = A[None], B[None], E[None]
        d1 = _cross(Ej, Ai - Aj)
        d2 = _cross(Ej, Bi - Aj)
        d3 = _cross(Ei, Aj - Ai)
        d4 = _cross(Ei, Bj - Ai)
        proper = (d1 * d2 < 0) & (d3 * d4 < 0)

        eps = tol * size

        def on(Pt, S0, Es, Ls, dcross):          # Pt on the segment S0 + [0, 1] Es (|Es| = Ls)
            s = np.einsum("...k,...k->...", Pt - S0, Es)
            return (np.abs(dcross) <= eps * Ls) & (s >= -eps * Ls) & (s <= Ls * (Ls + eps))

        Li, Lj = L[i[:, 0]][:, None], L[None, :]
        touch = (on(Ai, Aj, Ej, Lj, d1) | on(Bi, Aj, Ej, Lj, d2) | on(Aj, Ai, Ei, Li, d3)
                 | on(Bj, Ai, Ei, Li, d4))
        bad = valid & (proper | touch)
        if np.any(bad):
            r, c = np.argwhere(bad)[0]
            return int(i[r, 0]), int(c)
    return None


def _as_points(value, field_name, what):
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(field_name, what, value) from None
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
        raise ParameterError(field_name, what, value)
    return arr


def _point(value, field_name):
    what = "a finite [y, z] point in m"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(field_name, what, value) from None
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ParameterError(field_name, what, value)
    return arr


def _finite_real(field_name, value, what="a finite real number"):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(field_name, what, value)
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(field_name, what, value)
    return value


def _positive(field_name, value, unit):
    what = f"a finite number > 0 ({unit})"
    v = _finite_real(field_name, value, what)
    if v <= 0:
        raise ParameterError(field_name, what, value)
    return v


def _check_ke(ke):
    what = "k_e in rad/m: real >= 0 (propagating) or negative imaginary -i*kappa (evanescent)"
    if isinstance(ke, bool) or not isinstance(ke, numbers.Number):
        raise ParameterError("ke", what, ke)
    ke = complex(ke)
    if not (math.isfinite(ke.real) and math.isfinite(ke.imag)):
        raise ParameterError("ke", what, ke)
    if ke.imag == 0.0 and ke.real >= 0.0:
        return complex(ke.real, 0.0)
    if ke.real == 0.0 and ke.imag < 0.0:
        return complex(0.0, ke.imag)
    raise ParameterError("ke", what, ke)


# ----------------------------------------------------------------------------- quadrature


def _quad(kern, X, Y, NY, W, NX=None, grad=False):
    """Sum over the last axis of the kernels at field points X and quadrature points Y.

    X (..., 2) broadcast against Y (..., q, 2); NY (..., 2) source normals (broadcast as X);
    W (..., q) weights in m; NX (..., 2) field normals or None. Returns a dict with
    ``S = sum W G``, ``D = sum W dG/dn_y``, and with NX ``Kp = sum W dG/dn_x``; with
    ``grad`` ``gS = sum W grad_x G`` and ``gD = sum W grad_x dG/dn_y`` (last axis 2).
    """
    R = X[..., None, :] - Y
    r = np.sqrt(R[..., 0] ** 2 + R[..., 1] ** 2)
    G, g1 = kern.g(r)
    out = {"S": np.sum(W * G, axis=-1)}
    rn_y = R[..., 0] * NY[..., None, 0] + R[..., 1] * NY[..., None, 1]
    g1r = g1 / r
    out["D"] = -np.sum(W * g1r * rn_y, axis=-1)
    if NX is not None:
        rn_x = R[..., 0] * NX[..., None, 0] + R[..., 1] * NX[..., None, 1]
        out["Kp"] = np.sum(W * g1r * rn_x, axis=-1)
    if grad:
        out["gS"] = np.sum((W * g1r)[..., None] * R, axis=-2)
        c2 = kern.g2(r) / r ** 2
        out["gD"] = -(np.sum((W * c2 * rn_y)[..., None] * R, axis=-2)
                      + np.sum(W * g1r, axis=-1)[..., None] * NY)
    return out


def _integrals(kern, X, A, B, *, NX=None, self_diag=False, grad=False, hyper=False):
    """Element integrals of the kernels over the segments A[j] -> B[j] at the points X.

    X (m, 2) field points (m); A, B (n, 2) segment ends (the source normal is the tangent
    ``(B - A)/L`` turned by -90 degrees). Returns a dict of (m, n) arrays:
    ``S[i, j] = int_j G(x_i, y) ds``, ``D[i, j] = int_j dG/dn_y ds``, with ``NX`` also
    ``Kp[i, j] = int_j dG/dn_x ds`` and with ``hyper`` ``H[i, j] = d/dn_x int_j dG/dn_y ds``
    (Maue: ``k_e^2 (n_i.n_j) S_ij + t_i.(grad G(x_i, A_j) - grad G(x_i, B_j))``); with
    ``grad`` (m, n, 2) arrays ``gS``, ``gD``.

    ``self_diag``: X[i] is the midpoint of segment i (collocation); the log singularity of G is
    integrated analytically, ``int_{-h}^{h} -ln|s|/(2 pi) ds = -(h ln h - h)/pi``, plus graded Gauss
    panels on each half for ``G + ln(r)/(2 pi)``; the straight-element ``D_ii = Kp_ii = 0``.
    Near elements (distance < length) use the sinh-transformed rule of :func:`_sinh_rule`.
    """
    m, n = len(X), len(A)
    E = B - A
    L = np.hypot(E[:, 0], E[:, 1])
    T = E / L[:, None]
    N = np.stack([T[:, 1], -T[:, 0]], axis=1)
    dt = kern.dtype
    keys = ["S", "D"] + (["Kp"] if NX is not None else [])
    out = {k: np.zeros((m, n), dt) for k in keys}
    if grad:
        out["gS"] = np.zeros((m, n, 2), dt)
        out["gD"] = np.zeros((m, n, 2), dt)
    if m == 0 or n == 0:
        if hyper:
            out["H"] = np.zeros((m, n), dt)
        return out

    # far: every pair with GAUSS_FAR points (near and self pairs are overwritten below)
    u, w = _GL_FAR
    Y = A[:, None, :] + u[None, :, None] * E[:, None, :]          # (n, q, 2)
    W = w[None, :] * L[:, None]                                     # (n, q)
    chunk = max(1, _CHUNK_ENTRIES // (n * len(u)))
    for s0 in range(0, m, chunk):
        sl = slice(s0, s0 + chunk)
        res = _quad(kern, X[sl, None, :], Y[None], N[None], W[None],
                    None if NX is None else NX[sl, None, :], grad)
        for k in res:
            out[k][sl] = res[k]

    # near pairs (distance < length): sinh-transformed Gauss rule (Johnston & Elliott) that
    # clusters the points at the foot of the perpendicular; the element is first cut at the foot
    # so that each piece has the near-singularity at one of its ends.
    dist = _segment_distance(X, A, B)
    near = dist < L[None, :]
    if self_diag:
        near[np.arange(m), np.arange(m)] = False
    ii, jj = np.nonzero(near)
    if len(ii):
        us, ws = _near_rule(X, A, T, L, dist, ii, jj)
        Yn = A[jj, None, :] + us[:, :, None] * E[jj, None, :]
        Wn = ws * L[jj, None]
        step = max(1, _CHUNK_ENTRIES // us.shape[1])
        for s0 in range(0, len(ii), step):
            sl = slice(s0, s0 + step)
            res = _quad(kern, X[ii[sl]], Yn[sl], N[jj[sl]], Wn[sl], None if NX is None else NX[ii[sl]], grad)
            for k in res:
                out[k][ii[sl], jj[sl]] = res[k]

    if self_diag:
        idx = np.arange(m)
        h = 0.5 * L
        us, ws = _GL_SELF
        s = h[:, None] * us[None, :]
        G, _ = kern.g(s)
        Greg = G + np.log(s) / (2 * np.pi)
        out["S"][idx, idx] = 2.0 * h * np.sum(ws * Greg, axis=1) - (h * np.log(h) - h) / np.pi
        out["D"][idx, idx] = 0.0
        if NX is not None:
            out["Kp"][idx, idx] = 0.0
        if grad:
            raise ValueError("no gradient at collocation points")

    if hyper:
        TX = np.stack([-NX[:, 1], NX[:, 0]], axis=1)               # t = n turned by +90 degrees
        H = kern.ke2 * (NX @ N.T) * out["S"]
        for P, sign in ((A, 1.0), (B, -1.0)):
            R = X[:, None, :] - P[None, :, :]
            r = np.hypot(R[..., 0], R[..., 1])
            _, g1 = kern.g(r)
            H = H + sign * g1 / r * (R[..., 0] * TX[:, None, 0] + R[..., 1] * TX[:, None, 1])
        out["H"] = H
    return out


# ----------------------------------------------------------------------------- section


class Section:
    """A uniform cross-section: a polygon of straight constant elements.

    Parameters
    ----------
    nodes : array_like, (n, 2)
        ``[y, z]`` in m, n >= 3, finite, no two consecutive nodes equal (do not repeat the first
        node at the end), not self-intersecting. Counter-clockwise (fluid on the right of the
        direction of travel, outward normal = tangent turned by -90 degrees). A clockwise
        polygon is reversed (``nodes[::-1]``); then ``reversed`` is True and element ``j`` of the
        section is element ``input_element_index[j]`` of the input, traversed backwards.
    closed : bool
        True: element ``j`` goes from node ``j`` to node ``j + 1`` and the last from node
        ``n - 1`` to node 0 (n elements). False: n - 1 elements, the polygon is closed by the
        ground ``z = 0`` between the last and the first node; both must lie on ``z = 0`` and
        only a ground plane (``"rigid"`` or an :class:`ImpedanceGround`) is accepted by :meth:`solve`.

    Attributes
    ----------
    nodes (n, 2) m; starts, ends (n_el, 2) m; lengths (n_el,) m; midpoints (n_el, 2) m
    (collocation points); tangents, normals (n_el, 2) unit vectors (outward normals);
    size (m, the diagonal of the bounding box of the nodes); area (m^2, of the closed polygon);
    parent_element (n_el,) the element of the section this one was refined from.
    """

    def __init__(self, nodes, *, closed=True):
        what = "an (n, 2) array of finite [y, z] node positions in m, n >= 3"
        V = _as_points(nodes, "nodes", what)
        if len(V) < 3:
            raise ParameterError("nodes", what, nodes)
        if not isinstance(closed, bool):
            raise ParameterError("closed", "True or False", closed)
        D = float(np.hypot(*(V.max(axis=0) - V.min(axis=0))))
        if D <= 0:
            raise ParameterError("nodes", "nodes that are not all equal", nodes)
        step = np.diff(V, axis=0) if not closed else np.roll(V, -1, axis=0) - V
        lengths = np.hypot(step[:, 0], step[:, 1])
        short = lengths <= LENGTH_TOL * D
        if np.any(short):
            j = int(np.argmax(short))
            note = ("repeated node" if j < len(V) - 1 else "the last node repeats the first; a closed "
                    "section joins them itself")
            raise ParameterError("nodes", "elements of non-zero length (no consecutive equal nodes)",
                                 nodes, note=f"element {j}: {note}")
        area = 0.5 * float(np.sum(_cross(V, np.roll(V, -1, axis=0))))
        if abs(area) <= LENGTH_TOL * D * D:
            raise ParameterError("nodes", "a polygon enclosing a non-zero area", nodes)
        hit = _self_intersection(V, 1e-12, D)
        if hit is not None:
            raise ParameterError("nodes", "a simple (not self-intersecting) polygon", nodes,
                                 note=f"edges {hit[0]} and {hit[1]} of the closed polygon meet")
        n_in = len(V) if closed else len(V) - 1
        self.reversed = area < 0
        if self.reversed:
            V = V[::-1].copy()
            self.input_element_index = (len(V) - 2 - np.arange(n_in)) % len(V)
        else:
            self.input_element_index = np.arange(n_in)
        self.nodes = V
        self.closed = closed
        self.area = abs(area)
        self.size = D
        if closed:
            self.starts, self.ends = V, np.roll(V, -1, axis=0)
        else:
            self.starts, self.ends = V[:-1], V[1:]
        E = self.ends - self.starts
        self.lengths = np.hypot(E[:, 0], E[:, 1])
        self.tangents = E / self.lengths[:, None]
        self.normals = np.stack([self.tangents[:, 1], -self.tangents[:, 0]], axis=1)
        self.midpoints = 0.5 * (self.starts + self.ends)
        self.parent_element = np.arange(self.n_elements)
        for a in (self.nodes, self.starts, self.ends, self.lengths, self.tangents, self.normals,
                  self.midpoints, self.input_element_index, self.parent_element):
            a.flags.writeable = False
        self._cache = {}

    # -- constructors ---------------------------------------------------------------------

    @classmethod
    def circle(cls, radius, n, center=(0.0, 0.0)) -> "Section":
        """Regular n-gon inscribed in the circle of ``radius`` (m) about ``center`` ([y, z], m).

        Node ``j`` at angle ``2 pi j / n``; element ``j`` has its midpoint at angle
        ``theta_j = 2 pi (j + 1/2) / n`` and radius ``radius cos(pi / n)``.
        """
        radius = _positive("radius", radius, "m")
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 3:
            raise ParameterError("n", "an integer number of elements >= 3", n)
        c = _point(center, "center")
        th = 2 * np.pi * np.arange(n) / n
        return cls(c + radius * np.stack([np.cos(th), np.sin(th)], axis=1))

    @classmethod
    def rectangle(cls, width, height, n_per_side=None, *, max_element_length=None,
                  center_bottom=(0.0, 0.0)) -> "Section":
        """Box ``width`` x ``height`` (m) standing on ``z = center_bottom[1]``, centred on
        ``y = center_bottom[0]``.

        Give either ``n_per_side`` (an integer, or a pair ``(n_width, n_height)``: elements on
        the horizontal and on the vertical sides) or ``max_element_length`` (m). Elements run
        counter-clockwise from the bottom-left corner: the bottom side first (left to right),
        then the right side, the top (right to left) and the left side.
        """
        width = _positive("width", width, "m")
        height = _positive("height", height, "m")
        if (n_per_side is None) == (max_element_length is None):
            raise ParameterError("n_per_side", "exactly one of n_per_side and max_element_length",
                                 (n_per_side, max_element_length))
        if n_per_side is not None:
            pair = n_per_side if isinstance(n_per_side, (tuple, list)) else (n_per_side, n_per_side)
            if len(pair) != 2 or any(isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1
                                     for v in pair):
                raise ParameterError("n_per_side", "an integer >= 1 or a pair of them", n_per_side)
            nw, nh = int(pair[0]), int(pair[1])
        else:
            h = _positive("max_element_length", max_element_length, "m")
            nw, nh = int(math.ceil(width / h - 1e-9)), int(math.ceil(height / h - 1e-9))
        c = _point(center_bottom, "center_bottom")
        y0, y1, z0, z1 = c[0] - width / 2, c[0] + width / 2, c[1], c[1] + height
        sw = np.arange(nw) / nw
        sh = np.arange(nh) / nh
        pts = np.concatenate([
            np.stack([y0 + width * sw, np.full(nw, z0)], 1),
            np.stack([np.full(nh, y1), z0 + height * sh], 1),
            np.stack([y1 - width * sw, np.full(nw, z1)], 1),
            np.stack([np.full(nh, y0), z1 - height * sh], 1)])
        return cls(pts)

    def refined(self, max_element_length) -> "Section":
        """The same polygon with every element cut into ``ceil(L / max_element_length)`` equal
        parts; ``parent_element`` of the result maps each new element to its element here."""
        h = _positive("max_element_length", max_element_length, "m")
        pieces = np.maximum(1, np.ceil(self.lengths / h - 1e-9).astype(int))
        pts, parent = [], []
        for j, m in enumerate(pieces):
            f = np.arange(m)[:, None] / m
            pts.append(self.starts[j] + f * (self.ends[j] - self.starts[j]))
            parent.extend([j] * m)
        if not self.closed:
            pts.append(self.ends[-1:])
        new = Section(np.concatenate(pts), closed=self.closed)
        new.parent_element = np.asarray(self.parent_element)[np.array(parent)]
        new.parent_element.flags.writeable = False
        return new

    # -- geometry -------------------------------------------------------------------------

    def __repr__(self):
        kind = "closed" if self.closed else "open (closed by the ground)"
        return (f"Section({self.n_elements} elements, {kind}, perimeter {self.perimeter:.4g} m, "
                f"area {self.area:.4g} m^2)")

    @property
    def n_elements(self) -> int:
        return len(self.lengths)

    @property
    def perimeter(self) -> float:
        return float(np.sum(self.lengths))

    def contains(self, points) -> np.ndarray:
        """Which points ``(m, 2)`` (m) lie strictly inside the polygon (closed by the ground for
        an open section): (m,) bool."""
        P = _as_points(points, "points", "an (m, 2) array of finite [y, z] points in m")
        return _points_in_polygon(P, self.nodes)

    def _ground_setup(self, ground):
        ground = _check_ground(ground)
        key = ("ground", None if ground is None else "plane")   # the same mask for every ground plane
        if key in self._cache:
            return self._cache[key]
        tol = GROUND_TOL * self.size
        if ground is None:
            if not self.closed:
                raise ParameterError("ground", "'rigid' or an ImpedanceGround for an open section (it is "
                                     "closed by the ground)", ground)
            active = np.ones(self.n_elements, bool)
        else:
            zmin = float(np.min(self.nodes[:, 1]))
            if zmin < -tol:
                raise ParameterError("ground", "a section in z >= 0 above the ground plane", ground,
                                     note=f"lowest node at z = {zmin:g} m")
            if not self.closed and (abs(self.nodes[0, 1]) > tol or abs(self.nodes[-1, 1]) > tol):
                raise ParameterError("nodes", "an open section whose first and last nodes lie on z = 0",
                                     self.nodes)
            on = np.abs(self.nodes[:, 1]) <= tol
            on_s = on[: self.n_elements]
            on_e = np.roll(on, -1)[: self.n_elements] if self.closed else on[1:]
            active = ~(on_s & on_e)
            if not np.any(active):
                raise ParameterError("nodes", "a section with elements above the ground", self.nodes)
        self._cache[key] = active
        return active

    def _chief_points(self, n_chief):
        key = ("chief", n_chief)
        if key in self._cache:
            return self._cache[key]
        rng = np.random.default_rng(CHIEF_SEED)
        lo, hi = self.nodes.min(axis=0), self.nodes.max(axis=0)
        cand = lo + rng.random((4000, 2)) * (hi - lo)
        cand = cand[_points_in_polygon(cand, self.nodes)]
        if len(cand) == 0:
            raise ParameterError("n_chief", "a section with an interior for CHIEF points", n_chief)
        V2 = np.roll(self.nodes, -1, axis=0)
        d = _min_segment_distance(cand, self.nodes, V2)
        cand = cand[d >= 0.3 * d.max()]
        chosen = [0]
        dmin = np.hypot(*(cand - cand[0]).T)
        for _ in range(min(n_chief, len(cand)) - 1):
            nxt = int(np.argmax(dmin))
            chosen.append(nxt)
            dmin = np.minimum(dmin, np.hypot(*(cand - cand[nxt]).T))
        pts = cand[chosen]
        self._cache[key] = pts
        return pts

    # -- solving --------------------------------------------------------------------------

    def solve(self, freq, kx, vn, receivers=None, ground=None, *, method="chief", chief=None,
              n_chief=N_CHIEF, chief_points=None, c=C_AIR, rho=RHO_AIR) -> "Solution":
        """Radiation of the section at frequency ``freq`` (Hz) and axial wavenumber ``kx`` (rad/m).

        ``k = 2 pi freq / c``, ``k_e**2 = k**2 - kx**2``; ``k_e = sqrt(k_e**2) >= 0`` if that is
        >= 0, else ``k_e = -i sqrt(kx**2 - k**2)``. Everything else as :meth:`solve_ke`.
        """
        freq = _positive("freq", freq, "Hz")
        kx = _finite_real("kx", kx, "a finite real axial wavenumber in rad/m")
        c = _positive("c", c, "m/s")
        k = 2 * np.pi * freq / c
        ke2 = k * k - kx * kx
        ke = complex(math.sqrt(ke2), 0.0) if ke2 >= 0 else complex(0.0, -math.sqrt(-ke2))
        return self._solve(freq, ke, abs(kx), vn, receivers, ground, method, chief, n_chief,
                           chief_points, c, rho)

    def solve_ke(self, freq, ke, vn, receivers=None, ground=None, *, method="chief", chief=None,
                 n_chief=N_CHIEF, chief_points=None, c=C_AIR, rho=RHO_AIR) -> "Solution":
        """Radiation at frequency ``freq`` (Hz) for a given ``k_e`` (rad/m).

        Parameters
        ----------
        ke : real >= 0 or ``-1j * kappa`` (kappa > 0)
            The 2D wavenumber. The solution depends on ``(freq, kx)`` only through ``k_e`` and the
            factor ``w rho`` of the boundary data: at fixed ``k_e`` every pressure and the power
            are proportional to ``freq`` (and to ``rho``), so tabulate over ``k_e`` at one
            frequency and rescale (see :func:`tabulate`).
        vn : complex scalar or (n_el,)
            Normal velocity of each element (m/s, outward positive); a scalar is uniform.
            Ignored on ground elements.
        receivers : (m, 2) or None
            Field points [y, z] in m, outside the section (and in z >= 0 with the ground).
        ground : None (free field), "rigid" or an :class:`ImpedanceGround` (locally reacting plane;
            its admittance acts with ``k beta``, ``k = 2 pi freq / c``; Delany-Bazley's with ``rho``)
        method : "chief" (default), "burton-miller" or "none"; ``chief=False`` is "none".
        n_chief, chief_points : number of CHIEF points, or the points (k, 2) themselves (inside).
        c, rho : speed of sound (m/s) and density (kg/m^3).
        """
        ke = _check_ke(ke)
        freq = _positive("freq", freq, "Hz")
        c = _positive("c", c, "m/s")
        k = 2 * np.pi * freq / c
        ke2 = k * k - (ke * ke).real
        kx = math.sqrt(max(ke2, 0.0)) if ke2 >= -1e-12 * k * k else float("nan")
        return self._solve(freq, ke, kx, vn, receivers, ground, method, chief, n_chief,
                           chief_points, c, rho)

    def _options(self, method, chief, n_chief, chief_points):
        if method not in _METHODS:
            raise ParameterError("method", "'chief', 'burton-miller' or 'none'", method)
        if chief is not None:
            if not isinstance(chief, bool):
                raise ParameterError("chief", "True, False or None", chief)
            if method == "chief":
                method = "chief" if chief else "none"
            elif chief:
                raise ParameterError("chief", f"not True together with method={method!r}", chief)
        pts = None
        if method == "chief":
            if chief_points is not None:
                pts = _as_points(chief_points, "chief_points", "a (k, 2) array of points inside the section")
                if len(pts) == 0 or not np.all(self.contains(pts)):
                    raise ParameterError("chief_points", "points strictly inside the section", chief_points)
            else:
                if isinstance(n_chief, bool) or not isinstance(n_chief, numbers.Integral) or n_chief < 1:
                    raise ParameterError("n_chief", "an integer >= 1", n_chief)
                pts = self._chief_points(int(n_chief))
        return method, pts

    def _vn(self, vn, active, n_rhs_ok=False):
        what = f"a finite complex scalar or a ({self.n_elements},) array of normal velocities in m/s"
        if n_rhs_ok:
            what = what[:-len(" in m/s")] + f" or ({self.n_elements}, n_shapes) in m/s"
        try:
            v = np.array(vn, dtype=complex)
        except (TypeError, ValueError):
            raise ParameterError("vn", what, vn) from None
        if v.ndim == 0:
            v = np.full(self.n_elements, complex(v))
        ok = v.shape[:1] == (self.n_elements,) and (v.ndim == 1 or (n_rhs_ok and v.ndim == 2 and v.shape[1] >= 1))
        if not ok or not np.all(np.isfinite(v)):
            raise ParameterError("vn", what, vn)
        v = v.copy()
        v[~active] = 0.0
        return v

    def _receivers(self, receivers, ground):
        if receivers is None:
            return None
        what = "an (m, 2) array of finite [y, z] points in m in the fluid"
        P = _as_points(receivers, "receivers", what)
        inside = _points_in_polygon(P, self.nodes)
        if np.any(inside):
            i = int(np.argmax(inside))
            raise ParameterError("receivers", what, receivers,
                                 note=f"receiver {i} {P[i].tolist()} is inside the section")
        V2 = np.roll(self.nodes, -1, axis=0)
        d = _min_segment_distance(P, self.nodes, V2)
        on = d <= GROUND_TOL * self.size
        if np.any(on):
            i = int(np.argmax(on))
            raise ParameterError("receivers", what, receivers,
                                 note=f"receiver {i} {P[i].tolist()} is on the boundary")
        if ground is not None and np.any(P[:, 1] < -GROUND_TOL * self.size):
            i = int(np.argmax(P[:, 1] < -GROUND_TOL * self.size))
            kind = "a rigid" if isinstance(ground, str) else "an impedance"
            raise ParameterError("receivers", what + f" (z >= 0 above {kind} ground)", receivers,
                                 note=f"receiver {i} {P[i].tolist()} is below the ground")
        return P

    def _operators(self, ke, ground, method, cpts, kb=None):
        """Kernel, active mask, system matrices (A, B) with ``A p = B q`` (least squares if A is
        tall: CHIEF rows appended), the segment sets (real elements, images) and the plane
        correction (None, or the :class:`_PlaneKernel` of an impedance ground) for ``ke``.
        ``kb``: ``k beta`` of a ground plane (0 for the rigid one)."""
        active = self._ground_setup(ground)
        kern = _Kernel(ke)
        X, NX = self.midpoints[active], self.normals[active]
        a, b = self.starts[active], self.ends[active]
        bm = method == "burton-miller" and kern.propagating
        use_chief = method == "chief" and kern.propagating
        segsets = [(a, b, True)]
        if ground is not None:
            mirror = np.array([1.0, -1.0])
            segsets.append((b * mirror, a * mirror, False))        # image: reversed, so n' = M n
        pk = _PlaneKernel(kern, kb) if (ground is not None and kb is not None and kb != 0) else None
        tot = None
        for A_, B_, self_diag in segsets:
            r = _integrals(kern, X, A_, B_, NX=NX if bm else None, self_diag=self_diag, hyper=bm)
            tot = r if tot is None else {k: tot[k] + r[k] for k in tot}
        if pk is not None:
            r = _impedance_integrals(pk, X, *segsets[1][:2], NX=NX if bm else None, hyper=bm)
            tot = {k: tot[k] + r[k] for k in tot}
        n = len(X)
        eye = np.eye(n)
        if bm:
            alpha = -1j / max(kern.k, 1.0 / self.size)
            Amat = 0.5 * eye - tot["D"] - alpha * tot["H"]
            Bmat = -(tot["S"] + alpha * (0.5 * eye + tot["Kp"]))
        else:
            Amat = 0.5 * eye - tot["D"]
            Bmat = -tot["S"]
        if use_chief:
            rc = None
            for A_, B_, _ in segsets:
                r = _integrals(kern, cpts, A_, B_)
                rc = r if rc is None else {k: rc[k] + r[k] for k in rc}
            if pk is not None:
                r = _impedance_integrals(pk, cpts, *segsets[1][:2])
                rc = {k: rc[k] + r[k] for k in rc}
            Amat = np.vstack([Amat, rc["D"]])
            Bmat = np.vstack([Bmat, rc["S"]])
        return kern, active, Amat, Bmat, segsets, pk

    def _solve_core(self, ke, q, ground, method, cpts, kb=None):
        """Surface pressure (n_act, n_rhs) for the normal derivatives q (n_act, n_rhs)."""
        kern, active, Amat, Bmat, segsets, pk = self._operators(ke, ground, method, cpts, kb)
        if kern.propagating or np.iscomplexobj(Amat):    # (an impedance ground makes evanescent operators complex)
            rhs = Bmat @ q
            if Amat.shape[0] == Amat.shape[1]:
                p = linalg.solve(Amat, rhs)
            else:
                p = linalg.lstsq(Amat, rhs, lapack_driver="gelsy")[0]
        else:                                     # real operators: keep real and imaginary parts apart
            rhs = np.hstack([Bmat @ q.real, Bmat @ q.imag])
            x = linalg.solve(Amat, rhs)
            nr = q.shape[1]
            p = x[:, :nr] + 1j * x[:, nr:]
            rhs = rhs[:, :nr] + 1j * rhs[:, nr:]
        res = np.linalg.norm(Amat @ p - rhs) / max(np.linalg.norm(rhs), 1e-300)
        return kern, active, p, (segsets, pk), float(res)

    def _field(self, kern, P, segsets, p, q, grad=False):
        """Pressure (and its gradient) at the points P by the representation formula.
        ``segsets``: ``(segment sets, plane correction or None)`` from :meth:`_solve_core`."""
        segsets, pk = segsets
        tot = None
        for A_, B_, _ in segsets:
            r = _integrals(kern, P, A_, B_, grad=grad)
            tot = r if tot is None else {k: tot[k] + r[k] for k in tot}
        if pk is not None:
            r = _impedance_integrals(pk, P, *segsets[1][:2], grad=grad)
            tot = {k: tot[k] + r[k] for k in tot}
        if grad:
            return (np.einsum("mnk,n...->mk...", tot["gD"], p) - np.einsum("mnk,n...->mk...", tot["gS"], q))
        return tot["D"] @ p - tot["S"] @ q

    def _prepare_ke(self, ke):
        if abs(ke) * self.size < KE_NUDGE:
            return complex(KE_NUDGE / self.size, 0.0), True
        return ke, False

    def _solve(self, freq, ke, kx, vn, receivers, ground, method, chief, n_chief, chief_points, c, rho):
        rho = _positive("rho", rho, "kg/m^3")
        active = self._ground_setup(ground)
        method, cpts = self._options(method, chief, n_chief, chief_points)
        v = self._vn(vn, active)
        P = self._receivers(receivers, ground)
        ke, nudged = self._prepare_ke(ke)
        omega = 2 * np.pi * freq
        q = (-1j * omega * rho) * v[active][:, None]
        kb = _plane_kbeta(ground, freq, c, rho)
        kern, active, p, segsets, res = self._solve_core(ke, q, ground, method, cpts, kb)
        ps = np.full(self.n_elements, np.nan + 0j)
        ps[active] = p[:, 0]
        pr = None if P is None else self._field(kern, P, segsets, p, q)[:, 0]
        return Solution(section=self, freq=freq, omega=omega, k=omega / c, k_e=ke, kx=kx, c=c, rho=rho,
                        ground=ground, admittance=None if kb is None else complex(kb / (omega / c)),
                        method=method if kern.propagating else "none",
                        chief_points=cpts if (method == "chief" and kern.propagating) else None,
                        ke_nudged=nudged, active=active, vn=v, surface_pressure=ps,
                        receivers=P, receiver_pressure=pr, residual=res,
                        _kern=kern, _segsets=segsets, _p=p, _q=q)


# ----------------------------------------------------------------------------- results


@dataclass(eq=False)
class Solution:
    """Result of :meth:`Section.solve` / :meth:`Section.solve_ke`.

    Attributes
    ----------
    surface_pressure : (n_el,) complex, Pa -- element-midpoint pressure; NaN on ground elements.
    receiver_pressure : (m,) complex, Pa, or None.
    power : float, W/m -- ``W = 1/2 Re sum_j p_j conj(v_j) L_j`` over the active elements
        (radiated power per unit length of track, time-averaged).
    radiation_efficiency : float -- ``sigma = W / (rho c P <|v|^2>)``, with the radiating perimeter
        ``P = sum_active L_j`` and the space- and time-averaged mean-square normal velocity
        ``<|v|^2> = sum_active |v_j|^2 L_j / (2 P)``; i.e. ``W / (rho c sum |v_j|^2 L_j / 2)``
        (NaN when vn = 0).
    receiver_velocity : (m, 2) complex, m/s -- ``[v_y, v_z] = -grad p / (i w rho)`` at the
        receivers (computed on first access); ``v_x = kx p / (w rho)``.
    k, k_e, kx, freq, omega : rad/m, rad/m (complex), rad/m (``|kx|``; NaN from ``solve_ke`` when
        ``k_e > k``), Hz, rad/s.
    active : (n_el,) bool -- elements that are part of the radiating boundary.
    ground, admittance : the ground given (None, "rigid" or an :class:`ImpedanceGround`) and the
        normalized admittance ``beta`` used at this frequency (0 for "rigid", None in free field).
        With an impedance ground ``power`` includes the power absorbed by the ground, so it is
        positive even for evanescent ``k_e`` when ``Re beta > 0``.
    method : "chief", "burton-miller" or "none" (what was used: evanescent k_e always "none").
    ke_nudged : bool -- k_e was 0 and replaced by ``KE_NUDGE / D``.
    residual : relative residual ``|A p - b| / |b|`` of the (least-squares) system.
    """

    section: Section
    freq: float
    omega: float
    k: float
    k_e: complex
    kx: float
    c: float
    rho: float
    ground: object
    admittance: Optional[complex]
    method: str
    chief_points: Optional[np.ndarray]
    ke_nudged: bool
    active: np.ndarray
    vn: np.ndarray
    surface_pressure: np.ndarray
    receivers: Optional[np.ndarray]
    receiver_pressure: Optional[np.ndarray]
    residual: float
    _kern: object = field(repr=False, default=None)
    _segsets: object = field(repr=False, default=None)
    _p: object = field(repr=False, default=None)
    _q: object = field(repr=False, default=None)
    _vel: object = field(repr=False, default=None)

    def __repr__(self):
        beta = "" if not isinstance(self.ground, ImpedanceGround) else f", beta={self.admittance:.6g}"
        return (f"Solution(freq={self.freq:g} Hz, k_e={self.k_e:.6g} rad/m, kx={self.kx:.6g} rad/m, "
                f"method={self.method!r}, ground={self.ground!r}{beta}, power={self.power:.6g} W/m, "
                f"{int(np.sum(self.active))} active elements, "
                f"{0 if self.receivers is None else len(self.receivers)} receivers)")

    @property
    def power(self) -> float:
        a = self.active
        return 0.5 * float(np.real(np.sum(self.surface_pressure[a] * np.conj(self.vn[a]) * self.section.lengths[a])))

    @property
    def radiation_efficiency(self) -> float:
        a = self.active
        ms = 0.5 * float(np.sum(np.abs(self.vn[a]) ** 2 * self.section.lengths[a]))
        return self.power / (self.rho * self.c * ms) if ms > 0 else float("nan")

    @property
    def receiver_velocity(self):
        if self.receivers is None:
            return None
        if self._vel is None:
            g = self.section._field(self._kern, self.receivers, self._segsets, self._p, self._q, grad=True)
            self._vel = -g[:, :, 0] / (1j * self.omega * self.rho)
        return self._vel


@dataclass(eq=False)
class KeTable:
    """Solutions over ``k_e`` at one frequency for one or more velocity shapes (:func:`tabulate`).

    ``surface_pressure`` (n_ke, n_el, n_shapes) Pa; ``receiver_pressure`` (n_ke, m, n_shapes) Pa or
    None; ``impedance`` (n_ke, n_shapes, n_shapes): ``Z[i, a, b] = sum_j conj(v_ja) p_jb L_j``
    (W/m per (m/s)^2 up to the factor 1/2), so that the power of the combination ``v = V @ c`` is
    ``1/2 Re(c^H Z c)``; ``power`` (n_ke, n_shapes) W/m of each shape alone.

    Scaling: at fixed ``k_e`` and vn every pressure is proportional to ``w rho`` and the power and
    impedance too, so the values at another frequency ``f`` (same ``k_e``) are those here times
    ``f / freq`` (:meth:`scale`). Not with an impedance ground: its admittance acts with
    ``k beta`` (``k = w / c``), so a table holds for its own frequency only (``scale`` refuses).
    """

    freq: float
    ke: np.ndarray
    surface_pressure: np.ndarray
    receiver_pressure: Optional[np.ndarray]
    impedance: np.ndarray
    power: np.ndarray
    ground: object = None
    admittance: Optional[complex] = None

    def scale(self, freq) -> float:
        """Factor that turns the tabulated values into those at ``freq`` (same k_e): ``freq / self.freq``."""
        f = _positive("freq", freq, "Hz")
        if isinstance(self.ground, ImpedanceGround) and f != self.freq:
            raise ParameterError("freq", f"the table's own frequency {self.freq:g} Hz with an impedance ground "
                                 "(it acts with k*beta, k = 2 pi f / c: tabulate again at this frequency)", freq)
        return f / self.freq


def tabulate(section: Section, freq, ke_values, vn, receivers=None, ground=None, *, method="chief",
             chief=None, n_chief=N_CHIEF, chief_points=None, c=C_AIR, rho=RHO_AIR) -> KeTable:
    """Solve for every ``k_e`` in ``ke_values`` (each real >= 0 or negative imaginary, rad/m) at
    ``freq`` (Hz), for ``vn`` (n_el,) or several shapes (n_el, n_shapes) at once (one factorization
    per k_e). Interpolate the table in k_e (separately on the propagating and the evanescent branch:
    the pressure has a ``ln k_e`` singularity at 0) and rescale with :meth:`KeTable.scale` (rigid
    or no ground only: with an :class:`ImpedanceGround` tabulate per frequency).
    """
    freq = _positive("freq", freq, "Hz")
    c = _positive("c", c, "m/s")
    rho = _positive("rho", rho, "kg/m^3")
    try:
        kes = [_check_ke(k) for k in np.atleast_1d(np.asarray(ke_values)).ravel().tolist()]
    except ParameterError as e:
        raise ParameterError("ke_values", "a list of k_e values (real >= 0 or negative imaginary)", ke_values) from e
    active = section._ground_setup(ground)
    method, cpts = section._options(method, chief, n_chief, chief_points)
    kb = _plane_kbeta(ground, freq, c, rho)
    V = section._vn(vn, active, n_rhs_ok=True)
    if V.ndim == 1:
        V = V[:, None]
    P = section._receivers(receivers, ground)
    omega = 2 * np.pi * freq
    q = (-1j * omega * rho) * V[active]
    L = section.lengths[active]
    n_ke, ns = len(kes), V.shape[1]
    ps = np.full((n_ke, section.n_elements, ns), np.nan + 0j)
    pr = None if P is None else np.zeros((n_ke, len(P), ns), complex)
    Z = np.zeros((n_ke, ns, ns), complex)
    for i, ke in enumerate(kes):
        ke, _ = section._prepare_ke(ke)
        kern, _, p, segsets, _ = section._solve_core(ke, q, ground, method, cpts, kb)
        ps[i][active] = p
        Z[i] = np.conj(V[active]).T @ (p * L[:, None])
        if P is not None:
            pr[i] = section._field(kern, P, segsets, p, q)
    power = 0.5 * np.real(np.einsum("iaa->ia", Z))
    return KeTable(freq=freq, ke=np.array(kes), surface_pressure=ps, receiver_pressure=pr,
                   impedance=Z, power=power, ground=ground,
                   admittance=None if kb is None else complex(kb / (omega / c)))
