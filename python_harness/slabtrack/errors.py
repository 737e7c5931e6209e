"""The one exception type for bad input: :class:`ParameterError`.

Every input problem the user can fix (a track file, a function argument, a
command-line option) ends up as a :class:`ParameterError`. Its message starts with
the dotted key or argument name, then says what was expected and what arrived::

    fastener.per_slab: expected an integer, got 10.5 (float)

The compiled extension raises its own ``slabtrack._core.ParameterError`` with the
same ``"<dotted.key>: <text>"`` convention; :func:`from_core_error` turns it into
this class (``slabtrack.track`` does that at its single call point into the core).
"""

from __future__ import annotations

import reprlib

__all__ = ["ParameterError", "from_core_error", "describe_value"]

_NOT_GIVEN = object()

# Values shown in messages are abbreviated so that a 10 000-element array does not
# flood the terminal.
_short_repr = reprlib.Repr()
_short_repr.maxlist = 6
_short_repr.maxtuple = 6
_short_repr.maxstring = 60
_short_repr.maxother = 60


def describe_value(value: object) -> str:
    """Short text for a value that arrived, with its Python type: ``'abc' (str)``."""
    return f"{_short_repr.repr(value)} ({type(value).__name__})"


class ParameterError(ValueError):
    """A parameter, argument or track-file entry is missing, of the wrong type or out of range.

    Attributes
    ----------
    field : str
        The dotted key (``"fastener.stiffness"``) or argument name (``"freqs"``) at
        fault; ``""`` when the problem concerns a whole document (e.g. invalid JSON).
    expected : str or None
        What was expected, in words (None for messages that came from the core).
    got : object
        The value that arrived (absent for messages that came from the core).
    """

    def __init__(self, field: str, expected: str, got: object = _NOT_GIVEN, *, note: str = ""):
        self.field = field
        self.expected = expected
        self.got = None if got is _NOT_GIVEN else got
        text = f"expected {expected}"
        if got is not _NOT_GIVEN:
            text += f", got {describe_value(got)}"
        if note:
            text += f" ({note})"
        super().__init__(f"{field}: {text}" if field else text)

    @classmethod
    def from_message(cls, field: str, message: str) -> "ParameterError":
        """An error whose full text is ``message`` (kept verbatim), blamed on ``field``."""
        err = cls.__new__(cls)
        ValueError.__init__(err, message)
        err.field = field
        err.expected = None
        err.got = None
        return err

    def in_source(self, source: str) -> "ParameterError":
        """The same error with ``" [in <source>]"`` appended (e.g. the track file path)."""
        err = self.from_message(self.field, f"{self} [in {source}]")
        err.expected, err.got = self.expected, self.got
        return err


def from_core_error(exc: BaseException) -> ParameterError:
    """Convert a ``slabtrack._core.ParameterError`` into a :class:`ParameterError`.

    The core's message has the form ``"<dotted.key>: <text>"``; the field is the text
    before the first ``": "`` (``""`` if there is none). The message is kept verbatim.
    """
    message = str(exc)
    field, sep, _ = message.partition(": ")
    return ParameterError.from_message(field.strip() if sep else "", message)
