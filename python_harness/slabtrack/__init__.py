"""slabtrack: vibration of a periodic slab track (one rail, half slabs) under stationary and
moving harmonic loads.

Pure-Python layer: track parameters (:mod:`slabtrack.params`), the :class:`Track` over the
compiled core ``slabtrack._core`` (:mod:`slabtrack.track`), band tables, plots and the
``slabtrack`` command line. Importing the package does not import the compiled core or
matplotlib.
"""

from importlib import metadata as _metadata

from .errors import ParameterError
from .params import TrackSpec, load_track_file
from .track import DecayRate, Dispersion, MovingLoadResult, PointReceptance, Track

try:
    __version__ = _metadata.version("slabtrack")
except _metadata.PackageNotFoundError:  # running from the source tree
    __version__ = "0+unknown"

__all__ = [
    "ParameterError",
    "TrackSpec",
    "load_track_file",
    "Track",
    "PointReceptance",
    "MovingLoadResult",
    "DecayRate",
    "Dispersion",
    "__version__",
]
