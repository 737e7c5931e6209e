"""One-third-octave bands (IEC 61260-1 base-10 system): the one band table.

Band ``n`` has the exact mid-frequency ``1000 * 10**(n/10)`` Hz and edges at the exact
mid-frequency times ``10**(-1/20)`` and ``10**(+1/20)``. Its nominal centre is the
rounded value used for labels (100, 125, 160, ... Hz). EN 15461 asks for at least the
bands 100 Hz to 5000 Hz (n = -10 .. 7, 18 bands).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BandTable",
    "third_octave_bands",
    "band_index",
    "bands_containing",
    "EN15461_BANDS",
]

# Nominal mantissas of one decade, times 100 so that the table is built in exact
# integer arithmetic (10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80 Hz for n = -20..-11).
_NOMINAL_MANTISSA_X100 = (100, 125, 160, 200, 250, 315, 400, 500, 630, 800)

# Band numbers covered by the table: 10 Hz (n = -20) to 20 kHz (n = 13).
_N_MIN, _N_MAX = -20, 13

# Half-band ratio of the base-10 system.
_HALF_BAND = 10.0 ** (1.0 / 20.0)


def _nominal(n: int) -> float:
    decade, step = divmod(n, 10)
    return _NOMINAL_MANTISSA_X100[step] * 10 ** (decade + 3) / 100


@dataclass(frozen=True)
class BandTable:
    """A run of consecutive one-third-octave bands. All arrays have shape (n_bands,).

    Attributes: ``index`` (band number n, 0 = 1 kHz), ``nominal`` (Hz), ``centre`` (exact
    base-10 mid-frequency, Hz), ``lower`` and ``upper`` (band edges, Hz).
    """

    index: np.ndarray
    nominal: np.ndarray
    centre: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


def _table(index) -> BandTable:
    index = np.asarray(index, dtype=int)
    centre = 1000.0 * 10.0 ** (index / 10.0)
    return BandTable(
        index=index,
        nominal=np.array([_nominal(int(n)) for n in index], dtype=float),
        centre=centre,
        lower=centre / _HALF_BAND,
        upper=centre * _HALF_BAND,
    )


def third_octave_bands(f_low: float = 100.0, f_high: float = 5000.0) -> BandTable:
    """The bands whose nominal centres lie in ``[f_low, f_high]`` Hz (10 Hz .. 20 kHz)."""
    return _table([n for n in range(_N_MIN, _N_MAX + 1) if f_low <= _nominal(n) <= f_high])


def band_index(frequency) -> np.ndarray:
    """Number n of the band containing each frequency (Hz > 0): the nearest exact centre
    on a log scale, ``round(10*log10(f/1000))``; nominal and exact centres map to their band."""
    f = np.asarray(frequency, dtype=float)
    return np.rint(10.0 * np.log10(f / 1000.0)).astype(int)


def bands_containing(frequencies) -> BandTable:
    """The band (one per frequency, in the order given) that contains each frequency, Hz."""
    index = np.atleast_1d(band_index(frequencies))
    if index.min() < _N_MIN or index.max() > _N_MAX:
        raise ValueError(f"frequencies outside the band table {_nominal(_N_MIN):g}.."
                         f"{_nominal(_N_MAX):g} Hz")
    return _table(index)


#: The EN 15461 range: nominal 100 Hz .. 5000 Hz, 18 bands.
EN15461_BANDS = third_octave_bands(100.0, 5000.0)
