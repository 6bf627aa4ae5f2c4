"""Exception hierarchy of keylfd.

Every error raised because of a user's input (a file, a field, an argument, a
command) is a :class:`KeylfdError`, which is a :class:`ValueError`.  Messages
name the offending file / field / keyframe and say what was expected, so that a
command-line front end can print ``str(err)`` as a single line.
"""

from __future__ import annotations

from collections.abc import Iterable


class KeylfdError(ValueError):
    """Base class of every error keylfd raises on bad input."""


class DataError(KeylfdError):
    """Arrays of the wrong shape, non-finite values, non-unit quaternions, empty sets."""


class FormatError(KeylfdError):
    """A file that is truncated, edited, of another format or format version."""


class NotFittedError(KeylfdError):
    """A model was used before ``fit`` (or ``learn``) produced its parameters."""


class InvalidChoiceError(KeylfdError):
    """A name outside a fixed set of choices; the message lists the valid ones."""

    def __init__(self, what: str, value: object, choices: Iterable[object]):
        self.what = what
        self.value = value
        self.choices = tuple(choices)
        listed = ", ".join(repr(c) for c in self.choices)
        super().__init__(f"{what}: got {value!r}, expected one of {listed}")

    def __reduce__(self) -> tuple[object, ...]:
        # An error raised in a study worker is pickled back to the parent; the default reduction
        # would call __init__ with the message alone.
        return (type(self), (self.what, self.value, self.choices))


class ObjectNotFound(KeylfdError):
    """Perception found no plausible object of attention (occluded, empty, no table)."""


class SimulationError(KeylfdError):
    """The physics diverged (NaN, exploding velocities) or the scene is invalid."""


class CommandError(KeylfdError):
    """A teaching command that is not valid in the current state."""


class BackendError(KeylfdError):
    """A parallel backend (Ray) that is not installed, not reachable or failed to start."""
