import numpy as np
import pytest

from keylfd.study.trials.causes import add_causes, causes_of, pose_offsets
from keylfd.study.trials.monitoring import CAUSES, cause_table

OK_POSE = {"pose_error_x_m": 0.004, "pose_error_y_m": -0.003, "pose_error_yaw_deg": 1.0}
RAN = {"executed": 1.0, "n_keyframes": 5.0, **OK_POSE}


def test_success_has_no_cause():
    assert causes_of("close_box", True, {**RAN, "lid_angle_deg": 2.0}) == []
    assert causes_of("pour", None, RAN) == []


def test_physical_symptoms():
    assert causes_of("close_box", False, {**RAN, "lid_angle_deg": 60.0, "box_shift_m": 0.0,
                                          "box_tilt_deg": 0.0,
                                          "box_max_tilt_deg": 1.0}) == ["lid not closed"]
    # A box pushed off explains the open lid: one symptom, the push.
    assert causes_of("close_box", False, {**RAN, "lid_angle_deg": 60.0, "box_shift_m": 0.05,
                                          "box_tilt_deg": 0.0,
                                          "box_max_tilt_deg": 1.0}) == ["box pushed or tilted"]
    assert causes_of("close_box", False, {**RAN, "lid_angle_deg": 1.0, "box_shift_m": 0.0,
                                          "box_tilt_deg": 0.0,
                                          "box_max_tilt_deg": 12.0}) == ["box pushed or tilted"]
    assert causes_of("pour", False, {**RAN, "beans_in_cup": 30.0, "beans_spilled": 2.0}) == ["tilt too small"]
    assert causes_of("pour", False, {**RAN, "beans_in_cup": 0.0,
                                     "beans_spilled": 20.0}) == ["poured beside the bowl"]
    assert causes_of("touch", False, RAN) == ["other"]


def test_precedence_follows_the_pipeline():
    q = {**RAN, "pose_error_yaw_deg": 91.0, "plan_skipped_common_states": 1.0, "beans_in_cup": 30.0,
         "beans_spilled": 0.0}
    found = causes_of("pour", False, q)
    # The bowl is square: 91 degrees is 1 degree modulo its symmetry, not a misperception.
    assert found == ["skipped a demonstrated state", "tilt too small"]
    box = {**RAN, "pose_error_yaw_deg": 91.0, "plan_skipped_common_states": 1.0, "lid_angle_deg": 40.0}
    assert causes_of("close_box", False, box) == ["object pose misperceived", "skipped a demonstrated state",
                                                  "lid not closed"]
    assert causes_of("close_box", False, {**box, "executed": 0.0})[0] == "unreachable (IK)"
    assert causes_of("pour", False, {"executed": 0.0, "n_keyframes": 0.0, "beans_in_cup": 40.0})[0] == \
        "object not observed"
    assert causes_of("pour", False, {"executed": 0.0, "learned": 0.0, "beans_in_cup": 40.0})[0] == "no plan"
    assert set(causes_of("close_box", False, box)) <= set(CAUSES)


def test_a_constant_frame_offset_is_not_a_misperception():
    rows = [{"teacher": "T1", "success": False,
             "quantities": {**RAN, "pose_error_yaw_deg": yaw, "lid_angle_deg": 40.0}} for yaw in (-90, -88,
                                                                                                  92, -91)]
    xy, yaw = pose_offsets(rows, "close_box")
    assert yaw == pytest.approx(-90) and np.allclose(xy, [0.004, -0.003])
    add_causes(rows, "close_box")
    assert [r["failure_cause"] for r in rows] == ["lid not closed", "lid not closed",
                                                  "object pose misperceived",
                                                  "lid not closed"]
    assert rows[2]["failure_causes"] == ["object pose misperceived", "lid not closed"]
    table = cause_table(rows + [{"teacher": "T2", "failure_cause": None}])
    assert table["overall"] == {"object pose misperceived": 1, "lid not closed": 3}
    assert table["per_teacher"]["T2"] == {}
