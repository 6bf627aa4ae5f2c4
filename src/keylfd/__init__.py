"""keylfd: learn an action model and a goal model from the same keyframe demonstrations.

After Akgun & Thomaz, *Simultaneously Learning Actions and Goals from
Demonstration*.  The pipeline, in the order a skill goes through it:

* :mod:`keylfd.data` -- keyframe demonstrations and their files;
* :mod:`keylfd.hmm` -- Gaussian HMMs and the choice of their number of states;
* :mod:`keylfd.skill` -- a skill: the action model and the goal model learned together;
* :mod:`keylfd.execution` -- from the action model to a plan and a trajectory;
* :mod:`keylfd.monitoring` -- the goal model judging an execution (and its early stop and
  pre-condition check), with :mod:`keylfd.heldout` and :mod:`keylfd.ridge` for held-out thresholds;
* :mod:`keylfd.robot` -- the ``Robot`` / ``Camera`` protocols, the only boundary to a robot.

This core imports nothing of the outer layers: :mod:`keylfd.perception` (features from RGB-D),
:mod:`keylfd.sim` (the MuJoCo robot), :mod:`keylfd.teach` (the speech-command interaction),
:mod:`keylfd.study` (the simulated user study), :mod:`keylfd.ros` (bags) and :mod:`keylfd.cli`.
"""

from keylfd import _moved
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

_moved.install()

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
