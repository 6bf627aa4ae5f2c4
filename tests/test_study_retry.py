"""Retry episodes (keylfd.study.beyond.retry) without the simulator: the trials are stand-ins."""

from types import SimpleNamespace

from keylfd.execution.limits import MotionLimitError
from keylfd.study.beyond import retry


def test_a_plan_the_arm_refuses_is_a_failed_try_and_the_next_plan_is_tried(monkeypatch):
    calls = []

    def fake_trial(model, skill, pose, seed, plan, watch, judge):
        calls.append(seed)
        if len(calls) == 1:
            raise MotionLimitError("sample 7 exceeds the workspace", 7, 0.07)
        return SimpleNamespace(judge={"success": True}, log_likelihood=-3.0, stopped_at=None, success=True,
                               quantities={"n_keyframes": 4.0})

    untouched = []
    monkeypatch.setattr(retry, "run_trial", fake_trial)
    monkeypatch.setattr(retry, "untouched",
                        lambda skill, pose, seed: untouched.append(seed) or (False, float("-inf"), (),
                                                                             {"executed": 0.0}))
    model = SimpleNamespace(judge=SimpleNamespace(progress=None))
    ep = retry.retry_episode(model, "close_box", 0, [11, 12, 13], None, None, plan_seed=5, tries=3)
    assert calls == [11, 12] and untouched == [11]  # try 2 was judged a success: no third try
    first, second = ep["tries"]
    assert first["refused"].startswith("sample 7") and not first["success"] and not first["judged_success"]
    assert first["quantities"] == {"executed": 0.0, "limits": 0.0}
    assert second["judged_success"] and ep["success"] and ep["n_tries"] == 2
