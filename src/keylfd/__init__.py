"""keylfd: learn an action model and a goal model from the same keyframe demonstrations.

After Akgun & Thomaz, *Simultaneously Learning Actions and Goals from
Demonstration*.  The core (``demo``, ``hmm``, ``action``, ``monitor``,
``skill``) is independent of perception, simulation and teaching.
"""

from keylfd.errors import (
    CommandError,
    DataError,
    FormatError,
    InvalidChoiceError,
    KeylfdError,
    NotFittedError,
    ObjectNotFound,
    SimulationError,
)

__version__ = "0.1.0"

__all__ = [
    "CommandError",
    "DataError",
    "FormatError",
    "InvalidChoiceError",
    "KeylfdError",
    "NotFittedError",
    "ObjectNotFound",
    "SimulationError",
    "__version__",
]
