"""Errors raised in a study worker come back to the parent by pickling: every KeylfdError must round-trip."""

import pickle

from keylfd.errors import DataError, InvalidChoiceError
from keylfd.execution.limits import MotionLimitError


def test_errors_with_their_own_arguments_survive_pickling():
    for err in (MotionLimitError("sample 3 exceeds the speed limit", 3, 0.25),
                InvalidChoiceError("planner", "fast", ("alg1", "coverage")), DataError("bad")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
    back = pickle.loads(pickle.dumps(MotionLimitError("m", 3, 0.25)))
    assert (back.sample, back.time) == (3, 0.25)
    back = pickle.loads(pickle.dumps(InvalidChoiceError("planner", "fast", ("alg1",))))
    assert (back.what, back.value, back.choices) == ("planner", "fast", ("alg1",))
