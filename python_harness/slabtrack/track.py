"""The periodic slab track: :class:`Track`, over the compiled core ``slabtrack._core``.

Conventions (``/work/shared/THEORY.md``): time factor ``exp(i*w*t)``, displacement and
force positive downward, receptances in m/N for a unit force on the rail. Positions
``x`` are along the track, m, from the start of cell 0 (= start of the first slab).
Frequencies are in Hz.

Array arguments accept scalars or array-likes; a scalar becomes a length-1 axis, so the
result shapes are always the documented ones. Inputs are checked here (finite values,
frequencies > 0, speed >= 0) and raise :class:`~slabtrack.errors.ParameterError` naming
the argument; the core's own parameter errors are translated in :func:`_call_core`, the
one call point into the extension.
"""

from __future__ import annotations

import importlib
import math
import numbers
import os
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from . import bands as _bands
from .errors import ParameterError, from_core_error
from .params import TrackSpec, load_track_file

__all__ = [
    "Track",
    "PointReceptance",
    "MovingLoadResult",
    "DecayRate",
    "Dispersion",
    "MovingSpectrum",
    "DB_PER_NEPER",
    "EN15461_MAX_BAYS",
]

#: dB per neper of amplitude: attenuation in dB/m = -DB_PER_NEPER * Im(b) = 8.686 * |Im b|.
DB_PER_NEPER = 20.0 / math.log(10.0)

#: The farthest EN 15461 response position, in fastener bays (clause 6.7, Fig. 2).
EN15461_MAX_BAYS = 66

_CORE_MODULE = "slabtrack._core"


def _load_core():
    """Import the compiled extension, with a clear message if it is not built."""
    try:
        return importlib.import_module(_CORE_MODULE)
    except ImportError as exc:
        raise ImportError(
            f"the compiled extension {_CORE_MODULE} is not available ({exc}); "
            "build and install the package (pip install .) to compute track responses"
        ) from exc


def _call_core(core, fn, *args):
    """Call into the core; its ParameterError becomes :class:`ParameterError` here only."""
    try:
        return fn(*args)
    except core.ParameterError as exc:
        raise from_core_error(exc) from None


# ----------------------------------------------------------------------------- input checks


def _array_1d(name: str, value, unit: str, *, positive: bool = False,
              nonnegative: bool = False) -> np.ndarray:
    """A finite float64 1-D C-contiguous array from a scalar or array-like."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # ragged nested sequences
        raw = np.asarray(None)
    if raw.dtype.kind not in "iuf":  # rejects bool, str, None, objects
        raise ParameterError(name, f"a number or 1-D array of numbers in {unit}", value)
    arr = raw.astype(float)
    if arr.ndim > 1:
        raise ParameterError(name, f"a number or 1-D array in {unit}", value,
                             note=f"shape {arr.shape}")
    arr = np.ascontiguousarray(np.atleast_1d(arr))
    if arr.size == 0:
        raise ParameterError(name, f"at least one value in {unit}", value)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"finite values in {unit}", value)
    if positive and not np.all(arr > 0.0):
        raise ParameterError(name, f"values > 0 {unit}", float(arr[~(arr > 0.0)][0]))
    if nonnegative and not np.all(arr >= 0.0):
        raise ParameterError(name, f"values >= 0 {unit}", float(arr[~(arr >= 0.0)][0]))
    return arr


def _scalar(name: str, value, unit: str, *, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        if not (isinstance(value, np.ndarray) and value.ndim == 0
                and np.issubdtype(value.dtype, np.number)):
            raise ParameterError(name, f"a single number in {unit}", value)
    out = float(value)
    if not math.isfinite(out):
        raise ParameterError(name, f"a finite number in {unit}", value)
    if nonnegative and out < 0.0:
        raise ParameterError(name, f"a value >= 0 {unit}", value)
    return out


def _count(name: str, value, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ParameterError(name, f"an integer >= {minimum}", value)
    return int(value)


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class PointReceptance:
    """Point receptances at a few track positions (load and response at the same x).

    ``freqs`` (n_freq,) Hz; ``positions`` (n_points,) m; ``labels`` n_points short names;
    ``rail`` and ``slab`` (n_freq, n_points) complex, m/N: rail displacement and slab
    displacement under the load point, for a unit harmonic force on the rail.
    """

    freqs: np.ndarray
    positions: np.ndarray
    labels: tuple
    rail: np.ndarray
    slab: np.ndarray


@dataclass(frozen=True)
class MovingLoadResult:
    """Steady response to a unit harmonic load ``exp(i*W*t)`` moving at constant speed.

    ``rail`` and ``slab`` (n_pos,) complex, m/N: envelopes ``u * exp(-i*W*t)`` of the
    rail displacement at the load and of the slab displacement under it, for load
    positions ``positions`` (n_pos,) m. ``harmonics`` (2N+1,) complex, m/N: coefficients
    A_n of the rail envelope, ``rail(x) = sum_n A_n exp(2*pi*i*n*x/L)``, for the
    ``orders`` n = -N..N (ints); the contact point sees them at ``sideband_freqs`` =
    ``freq + n*speed/L`` Hz. ``speed`` m/s, ``freq`` Hz, ``cell_length`` L (m),
    ``fastener_positions`` (m) within the cell. ``pad`` (n_pos,) complex, N/N: envelope of
    the force in the fastener nearest the load, positive compressing the pad; ``slab_seat``
    (n_pos,) complex, m/N: the support displacement under that fastener (what the FMU's
    ``slab_displacement`` reports).
    """

    rail: np.ndarray
    slab: np.ndarray
    pad: np.ndarray
    slab_seat: np.ndarray
    harmonics: np.ndarray
    orders: np.ndarray
    positions: np.ndarray
    speed: float
    freq: float
    sideband_freqs: np.ndarray
    cell_length: float = float("nan")
    fastener_positions: np.ndarray = None
    #: observer offset xi from the load, m (0: at the load)
    offset: float = 0.0


@dataclass(frozen=True)
class DecayRate:
    """EN 15461 track decay rate per one-third-octave band.

    ``bands`` (n_bands,) nominal band centres, Hz; ``centres`` (n_bands,) exact
    base-10 centres, Hz; ``rate`` (n_bands,) dB/m; ``which`` "rail" or
    "slab"; ``x_ref`` (m) the response point; ``floor`` (dB/m) EN 15461 Formula 2,
    ``4.343 / x_max`` with ``x_max = 66`` fastener bays of the mean spacing
    ``cell_length / n_fasteners``; a band counts (``valid``) if ``rate >= 2*floor``.
    """

    bands: np.ndarray
    rate: np.ndarray
    centres: np.ndarray = None
    which: str = "rail"
    x_ref: float = float("nan")
    floor: float = float("nan")

    @property
    def valid(self) -> np.ndarray:
        """Bands whose rate is at least twice the measurement floor (EN 15461 6.7)."""
        return self.rate >= 2.0 * self.floor


@dataclass(frozen=True)
class Dispersion:
    """Free (Bloch) waves of the periodic track.

    ``freqs`` (n_freq,) Hz; ``wavenumbers`` (n_freq, n_waves) complex rad/m, waves
    decaying in +x (Im b <= 0), Re b in [-pi/L, pi/L); ``attenuation_db_per_m``
    (n_freq, n_waves) = -8.686 Im b, dB/m; ``cell_length`` L, m.
    """

    freqs: np.ndarray
    wavenumbers: np.ndarray
    attenuation_db_per_m: np.ndarray
    cell_length: float = float("nan")


# ----------------------------------------------------------------------------- Track


@dataclass(frozen=True)
class MovingSpectrum:
    """Fixed-frame wavenumber-frequency content of a moving-load response (see Track.moving_spectrum).

    ``b``, ``weight`` (rad/m, (n_b,)); ``omega`` (rad/s, (n_b,)); ``orders`` (2H+1,);
    ``wavenumbers`` (rad/m, (n_b, 2H+1)); ``rail`` and ``slab`` (m/N per rad/m, (n_b, 2H+1)).
    """

    b: np.ndarray
    weight: np.ndarray
    omega: np.ndarray
    orders: np.ndarray
    wavenumbers: np.ndarray
    rail: np.ndarray
    slab: np.ndarray
    speed: float
    freq: float
    cell_length: float

    def field(self, which: str, x, t) -> complex:
        """The rail ("rail") or support ("slab") field at track position x (m) and time t (s), m/N."""
        amp = self.rail if which == "rail" else self.slab
        phase = np.exp(1j * (self.wavenumbers * x + self.omega[:, None] * t))
        return complex((self.weight[:, None] * amp * phase).sum() / (2.0 * np.pi))


class Track:
    """An infinite periodic track (half track: one rail, half slabs) built from a :class:`TrackSpec`.

    Needs the compiled extension ``slabtrack._core`` (imported on construction).
    """

    def __init__(self, spec: TrackSpec | Mapping | None = None):
        if spec is None:
            spec = TrackSpec.default()
        elif isinstance(spec, Mapping):
            spec = TrackSpec.from_dict(spec)
        elif not isinstance(spec, TrackSpec):
            raise ParameterError("spec", "a TrackSpec or a nested parameter mapping", spec)
        self._spec = spec
        self._core = _load_core()
        self._model = _call_core(self._core, self._core.TrackModel, spec.to_flat())

    def kelvin_voigt_equivalent(self, reference_frequency: float) -> "Track":
        """The causal stand-in that the FMU integrates: every loss factor eta becomes a
        Kelvin-Voigt dashpot with the same loss at ``reference_frequency`` (Hz), i.e. loss
        ``eta f / f_ref`` at frequency f and the same static stiffness."""
        f_ref = float(reference_frequency)
        if not (math.isfinite(f_ref) and f_ref > 0.0):
            raise ParameterError("reference_frequency", "a finite frequency > 0 Hz", reference_frequency)
        other = object.__new__(Track)
        other._spec = self._spec
        other._core = self._core
        other._model = _call_core(self._core, self._model.kelvin_voigt, f_ref)
        return other

    @classmethod
    def default(cls) -> "Track":
        """The packaged default track."""
        return cls(TrackSpec.default())

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "Track":
        """A track from a JSON track file (see :mod:`slabtrack.params`)."""
        return cls(load_track_file(path))

    def __repr__(self) -> str:
        return (f"Track(support={self._spec.support_type!r}, cell_length={self.cell_length:g} m, "
                f"{len(self.fastener_positions)} fasteners per cell, source={self._spec.source!r})")

    # -- geometry

    @property
    def spec(self) -> TrackSpec:
        """The parameters this track was built from."""
        return self._spec

    @property
    def cell_length(self) -> float:
        """Length of the periodic cell, m."""
        return float(self._model.cell_length)

    @property
    def fastener_positions(self) -> np.ndarray:
        """Fastener positions in cell 0, m, from the cell start (as given to the core)."""
        return np.array(self._spec.fastener_positions, dtype=float)

    @property
    def middle_fastener(self) -> float:
        """The fastener nearest the middle of the first slab, m."""
        return self._spec.middle_fastener

    @property
    def middle_midspan(self) -> float:
        """Mid-span of the fastener bay nearest the middle of the first slab, m."""
        return self._spec.middle_midspan

    def cell_positions(self, n: int) -> np.ndarray:
        """``n`` equally spaced positions over one cell, ``k*L/n``, k = 0..n-1, m."""
        n = _count("n", n, minimum=1)
        return np.arange(n) * (self.cell_length / n)

    # -- stationary load

    def rail_receptance(self, x_load: float, x_resp, freqs) -> np.ndarray:
        """Rail receptance, complex (n_freq, n_x), m/N.

        Rail displacement at ``x_resp`` (m, scalar or (n_x,)) for a unit harmonic force
        on the rail at ``x_load`` (m) at frequencies ``freqs`` (Hz > 0, scalar or (n_freq,)).
        """
        x_load = _scalar("x_load", x_load, "m")
        x_resp = _array_1d("x_resp", x_resp, "m")
        freqs = _array_1d("freqs", freqs, "Hz", positive=True)
        return np.asarray(_call_core(self._core, self._model.rail_receptance, x_load, x_resp,
                                     freqs), dtype=complex)

    def slab_receptance(self, x_load: float, s_resp, freqs) -> np.ndarray:
        """Slab receptance, complex (n_freq, n_s), m/N.

        Slab displacement at track positions ``s_resp`` (m, scalar or (n_s,)) for a unit
        harmonic force on the rail at ``x_load`` (m), frequencies ``freqs`` (Hz > 0).
        A position in a joint gap (separate slabs) gives the nearer slab end (mid-gap: the slab
        behind); for sleepers, the nearest sleeper.
        """
        x_load = _scalar("x_load", x_load, "m")
        s_resp = _array_1d("s_resp", s_resp, "m")
        freqs = _array_1d("freqs", freqs, "Hz", positive=True)
        return np.asarray(_call_core(self._core, self._model.slab_receptance, x_load, s_resp,
                                     freqs), dtype=complex)

    def point_receptances(self, freqs, positions=None,
                          labels: Sequence[str] | None = None) -> PointReceptance:
        """Rail and slab point receptances (load and response at the same x), m/N.

        ``positions`` (m) default: (:attr:`middle_fastener`, :attr:`middle_midspan`) with
        labels ("fastener", "midspan").
        """
        freqs = _array_1d("freqs", freqs, "Hz", positive=True)
        if positions is None:
            positions = (self.middle_fastener, self.middle_midspan)
            labels = ("fastener", "midspan") if labels is None else labels
        positions = _array_1d("positions", positions, "m")
        if labels is None:
            labels = tuple(f"x={x:g}" for x in positions)
        labels = tuple(str(s) for s in labels)
        if len(labels) != len(positions):
            raise ParameterError("labels", f"{len(positions)} labels (one per position)", labels)
        rail = np.empty((freqs.size, positions.size), dtype=complex)
        slab = np.empty_like(rail)
        for j, x in enumerate(positions):
            rail[:, j] = self.rail_receptance(x, x, freqs)[:, 0]
            slab[:, j] = self.slab_receptance(x, x, freqs)[:, 0]
        return PointReceptance(freqs, positions, labels, rail, slab)

    # -- moving load

    def _moving_args(self, speed, freq, positions, n_harmonics):
        """The checked arguments of a moving-load call and the positions reduced to the cell."""
        speed = _scalar("speed", speed, "m/s", nonnegative=True)
        freq = _scalar("freq", freq, "Hz", nonnegative=True)
        positions = _array_1d("positions", positions, "m")
        if n_harmonics is None:
            n_harmonics = 4 * len(self.fastener_positions)
        n_harmonics = _count("n_harmonics", n_harmonics, minimum=0)
        return speed, freq, positions, n_harmonics, np.ascontiguousarray(np.mod(positions, self.cell_length))

    def moving_load(self, speed: float, freq: float, positions,
                    n_harmonics: int | None = None, offset: float = 0.0) -> MovingLoadResult:
        """Response to a unit load ``exp(2*pi*i*freq*t)`` on the rail moving at ``speed``.

        ``speed`` m/s (>= 0, below :meth:`critical_speed`), ``freq`` Hz (>= 0; 0 is a
        constant load), ``positions`` load positions, m (scalar or (n_pos,)); the
        response is periodic in the load position with period ``cell_length``, so
        positions are reduced modulo the cell length before the call and reported as
        given. ``n_harmonics`` N (default 4 * number of fasteners per cell): orders
        -N..N of the harmonics returned. ``.slab`` is the support displacement under the load;
        over a joint gap it is that of the nearer slab end (mid-gap: the slab behind), for
        sleepers that of the nearest sleeper.

        ``offset`` xi (m, default 0): observe the response at ``x_load + xi``, moving with the load
        (xi > 0 ahead of it): ``rail`` and ``harmonics`` A_n(xi) are then the rail displacement
        there, ``pad`` and ``slab_seat`` belong to the fastener nearest the observer, and ``slab``
        is NaN (not computed). This is the cross term between two wheels xi apart (docs/theory.md,
        "Several contacts").
        """
        offset = _scalar("offset", offset, "m")
        speed, freq, positions, n_harmonics, in_cell = self._moving_args(speed, freq, positions, n_harmonics)
        fasteners, cell = self.fastener_positions, self.cell_length
        # the binding's quadrature defaults, then the offset (only when there is one)
        extra = () if offset == 0.0 else (0.0, 0.0, 4, 2.0, True, offset)
        rail, slab, harmonics, pad, seat = _call_core(self._core, self._model.moving_load, speed, freq,
                                                      in_cell, n_harmonics, *extra)
        orders = np.arange(-n_harmonics, n_harmonics + 1)
        return MovingLoadResult(
            rail=np.asarray(rail, dtype=complex),
            slab=np.asarray(slab, dtype=complex),
            pad=np.asarray(pad, dtype=complex),
            slab_seat=np.asarray(seat, dtype=complex),
            harmonics=np.asarray(harmonics, dtype=complex),
            orders=orders,
            positions=positions,
            speed=speed,
            freq=freq,
            sideband_freqs=freq + orders * (speed / cell),
            cell_length=cell,
            fastener_positions=fasteners,
            offset=offset,
        )

    def moving_load_offsets(self, speed: float, freq: float, positions, offsets,
                            n_harmonics: int | None = None) -> list:
        """:meth:`moving_load` observed at several offsets (m) at once: one wavenumber pass for all
        of them (the cost of about one call), one :class:`MovingLoadResult` per offset, in order.
        An offset of 0 gives the point response (with ``slab`` NaN here: use :meth:`moving_load`)."""
        offsets = _array_1d("offsets", offsets, "m")
        speed, freq, positions, n_harmonics, in_cell = self._moving_args(speed, freq, positions, n_harmonics)
        fasteners, cell = self.fastener_positions, self.cell_length
        rail, harmonics, pad, seat = _call_core(self._core, self._model.moving_offsets, speed, freq, in_cell,
                                                np.ascontiguousarray(offsets), n_harmonics)
        orders = np.arange(-n_harmonics, n_harmonics + 1)
        nan = np.full(positions.shape, np.nan + 0j)
        return [MovingLoadResult(rail=np.asarray(rail[q]), slab=nan, pad=np.asarray(pad[q]),
                                 slab_seat=np.asarray(seat[q]), harmonics=np.asarray(harmonics[q]), orders=orders,
                                 positions=positions, speed=speed, freq=freq,
                                 sideband_freqs=freq + orders * (speed / cell), cell_length=cell,
                                 fastener_positions=fasteners, offset=float(xi))
                for q, xi in enumerate(offsets)]

    def moving_spectrum(self, speed: float, freq: float, n_harmonics: int | None = None) -> MovingSpectrum:
        """Fixed-frame wavenumber-frequency content of the response to the moving unit load.

        The rail field is ``u(x, t) = (1/2pi) sum_j weight[j] sum_n rail[j, n]
        exp(i (wavenumbers[j, n] x + omega[j] t))`` and the support field alike with ``slab``
        (for sleepers: point values at the sleepers). Component (j, n) vibrates at angular
        frequency ``omega[j] = 2 pi freq - b[j] speed`` with axial wavenumber
        ``wavenumbers[j, n] = b[j] + 2 pi n / L``: the input of a 2.5D radiation model. The grid
        covers |b| <= b_max (320 rad/m or more): far beyond the acoustic wavenumbers.
        """
        speed = _scalar("speed", speed, "m/s", nonnegative=True)
        freq = _scalar("freq", freq, "Hz", nonnegative=True)
        if n_harmonics is None:
            n_harmonics = 4 * len(self.fastener_positions)
        n_harmonics = _count("n_harmonics", n_harmonics, minimum=0)
        b, weight, omega, rail, slab = _call_core(self._core, self._model.moving_spectrum, speed, freq,
                                                  n_harmonics)
        orders = np.arange(-n_harmonics, n_harmonics + 1)
        b = np.asarray(b, dtype=float)
        return MovingSpectrum(
            b=b, weight=np.asarray(weight, dtype=float), omega=np.asarray(omega, dtype=float),
            orders=orders, wavenumbers=b[:, None] + 2.0 * np.pi * orders[None, :] / self.cell_length,
            rail=np.asarray(rail, dtype=complex), slab=np.asarray(slab, dtype=complex),
            speed=speed, freq=freq, cell_length=self.cell_length)

    def critical_speed(self) -> float:
        """Lowest critical speed of the track, m/s."""
        return float(_call_core(self._core, self._model.critical_speed))

    # -- free waves and decay

    def dispersion(self, freqs) -> Dispersion:
        """Bloch wavenumbers of the free waves at ``freqs`` (Hz > 0, scalar or (n_freq,))."""
        freqs = _array_1d("freqs", freqs, "Hz", positive=True)
        b = np.asarray(_call_core(self._core, self._model.dispersion, freqs), dtype=complex)
        return Dispersion(freqs, b, -DB_PER_NEPER * b.imag, self.cell_length)

    def decay_rate(self, bands=None, x_ref: float | None = None,
                   which: str = "rail") -> DecayRate:
        """EN 15461 decay rate (dB/m) of the ``which`` = "rail" or "slab" response.

        ``bands``: band centres, Hz (default the 18 nominal one-third octaves 100..5000
        Hz); each value stands for the one-third-octave band containing it, computed at
        its exact base-10 centre; the result reports the nominal centres. ``x_ref``: the
        response point, m (default :attr:`middle_midspan`, the mid-span of the fastener
        bay nearest the middle of the first slab).
        """
        if which not in ("rail", "slab"):
            raise ParameterError("which", "'rail' or 'slab'", which)
        if bands is None:
            bands = _bands.EN15461_BANDS.nominal
        bands = _array_1d("bands", bands, "Hz", positive=True)
        try:
            table = _bands.bands_containing(bands)
        except ValueError as exc:
            raise ParameterError("bands", "band centres within the one-third-octave table",
                                 bands, note=str(exc)) from None
        centres = np.ascontiguousarray(table.centre)
        x_ref = self.middle_midspan if x_ref is None else _scalar("x_ref", x_ref, "m")
        rate = np.asarray(_call_core(self._core, self._model.decay_rate, centres, x_ref, which),
                          dtype=float)
        bay = self.cell_length / len(self.fastener_positions)
        floor = 10.0 * math.log10(math.e) / (EN15461_MAX_BAYS * bay)
        return DecayRate(table.nominal, rate, centres, which, x_ref, floor)
