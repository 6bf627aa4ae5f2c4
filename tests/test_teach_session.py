"""The teaching state machine: every command in every state, recording, failures, robustness."""

from __future__ import annotations

import random

import numpy as np
import pytest
from _teach_fakes import BOX_SIZE, FakeWorld, box_points, box_pose
from scipy.spatial.transform import Rotation

from keylfd.teach.phrases import TABLE1, Command, normalize, parse_command
from keylfd.teach.session import Session
from keylfd.teach.store import Store

BEGIN, RELEASE, HOLD = "let's begin the experiment", "release your arm", "hold your arm"
NEW, WATCH, GUIDE = "let's learn a new skill", "watch me do it", "i will guide you"
START, GO, END, CLOSE, OPEN = "start here", "go here", "end here", "close your hand", "open your hand"
LEARN, TRY = "learn", "try it"
ALL = (BEGIN, RELEASE, HOLD, NEW, WATCH, GUIDE, START, GO, END, CLOSE, OPEN, LEARN, TRY)

# Written out from Table 1 and the documented design, independently of session.TRANSITIONS.
VALID = {
    "not started": {BEGIN},
    "idle": {RELEASE, HOLD, CLOSE, OPEN, NEW},
    "ready": {RELEASE, HOLD, CLOSE, OPEN, NEW, WATCH, GUIDE, START, LEARN, TRY},
    "demonstrating": {RELEASE, HOLD, CLOSE, OPEN, GO, END},
}
PREFIX = {
    "not started": [],
    "idle": [BEGIN],
    "ready": [BEGIN, NEW],
    "demonstrating": [BEGIN, NEW, START, GO],
}
NEXT = {  # state after a valid command
    ("not started", BEGIN): "idle", ("idle", NEW): "ready", ("ready", START): "demonstrating",
    ("demonstrating", END): "ready",
}


def make(world=None, skills=("touch", "close_box", "pour"), **kw):
    world = world or FakeWorld()
    store = Store(":memory:")
    session = Session(world, world, store, teacher="ann", skills=skills, perceive=world.perceive, **kw)
    return world, store, session


def run(session, commands):
    out = [session.handle(c) for c in commands]
    assert all(f.ok for f in out), [f.message for f in out if not f.ok]
    return out


def norm(phrases):
    return {normalize(p) for p in phrases}


def test_table1_has_exactly_the_eleven_phrases():
    assert [c.phrase.lower() for c in TABLE1] == [BEGIN, RELEASE, HOLD, NEW, WATCH, GUIDE.lower(),
                                                  START, GO, END, CLOSE, OPEN]


@pytest.mark.parametrize("text, cmd", [
    ("Let's begin the experiment", Command.BEGIN), ("LETS BEGIN THE EXPERIMENT!", Command.BEGIN),
    ("  let\u2019s   learn a new   skill. ", Command.NEW_SKILL), ("I will guide you.", Command.GUIDE),
    ("go here", Command.GO), ("Go, here?", Command.GO), ("try it", Command.TRY)])
def test_normalisation(text, cmd):
    assert parse_command(text) is cmd


@pytest.mark.parametrize("state", list(VALID))
@pytest.mark.parametrize("text", ALL)
def test_every_command_in_every_state(state, text):
    world, store, s = make()
    run(s, PREFIX[state])
    assert s.state.value == state
    assert norm(s.valid_phrases()) == norm(VALID[state])
    n_kf, n_events = len(s.keyframes), len(store.events())
    fb = s.handle(text)
    assert len(store.events()) == n_events + 1  # every command is logged, valid or not
    if text not in VALID[state]:
        assert not fb.ok and s.state.value == state and len(s.keyframes) == n_kf
        assert norm(fb.valid_commands) == norm(VALID[state])
        assert "cannot" in fb.message
        return
    if (state, text) in (("ready", TRY), ("ready", LEARN)):  # guarded: nothing demonstrated or learned yet
        assert not fb.ok and "learn" in fb.message and s.state.value == "ready"
        return
    assert fb.ok, fb.message
    assert s.state.value == NEXT.get((state, text), state)
    assert norm(fb.valid_commands) == norm(VALID[fb.state])
    if state == "demonstrating" and text in (GO, CLOSE, OPEN):
        assert len(s.keyframes) == n_kf + 1
        assert s.keyframes[-1].command == normalize(text).replace("lets", "let's")
    elif state == "demonstrating" and text == END:
        assert s.keyframes == [] and store.count_demos("ann", "touch") == 1
        assert store.list_demos()[0]["n_keyframes"] == n_kf + 1
    elif (state, text) == ("ready", START):
        assert len(s.keyframes) == 1
    else:
        assert len(s.keyframes) == n_kf
    if text == RELEASE:
        assert world.compliant
    if text == HOLD:
        assert not world.compliant
    if text in (CLOSE, OPEN):
        assert world.hand_closed == (text == CLOSE)


def test_garbage_text_changes_nothing():
    _, store, s = make()
    fb = s.handle("please do a backflip")
    assert not fb.ok and fb.command is None and "not a command" in fb.message
    assert s.state.value == "not started"


def test_a_near_miss_gets_a_suggestion_and_refusals_are_not_warnings(caplog):
    _, _, s = make()
    with caplog.at_level("INFO", logger="keylfd.teach.session"):
        fb = s.handle("Start her")
        assert not fb.ok and fb.message == "'start her' is not a command; did you mean 'start here'?"
        assert "did you mean" not in s.handle("please do a backflip").message
        assert not s.handle(END).ok
    # Front ends show the feedback; a warning would print every refusal a second time on stderr.
    assert len(caplog.records) == 3 and all(r.levelname == "INFO" for r in caplog.records)


def test_kinesthetic_keyframes_are_in_the_object_frame():
    world, store, s = make()
    run(s, [BEGIN, NEW, RELEASE, START])
    obj = world.box.copy()
    ee_poses = [world.ee.copy()]
    for dx, cmd in [(0.05, GO), (0.10, CLOSE), (0.15, END)]:
        world.ee = world.ee + np.array([dx, -dx, 0.02, 0, 0, 0, 0])
        world.box = box_pose(0.55 + dx, 0.0, 30.0)  # the box moves: the object frame stays the first one
        ee_poses.append(world.ee.copy())
        run(s, [cmd])
    demos = store.to_demoset("ann", "touch")
    assert len(demos) == 1 and demos[0].kind == "kinesthetic" and demos[0].n_keyframes == 4
    t_obj = np.eye(4)
    t_obj[:3, :3] = Rotation.from_quat(obj[3:], scalar_first=True).as_matrix()
    t_obj[:3, 3] = obj[:3]
    for kf, ee in zip(demos[0].keyframes, ee_poses):
        t_ee = np.eye(4)
        t_ee[:3, :3] = Rotation.from_quat(ee[3:], scalar_first=True).as_matrix()
        t_ee[:3, 3] = ee[:3]
        want = np.linalg.inv(t_obj) @ t_ee
        got = Rotation.from_quat(kf.action[3:], scalar_first=True).as_matrix()
        np.testing.assert_allclose(kf.action[:3], want[:3, 3], atol=1e-9)
        np.testing.assert_allclose(got, want[:3, :3], atol=1e-9)
    np.testing.assert_allclose(demos[0].object_pose, obj)
    assert demos[0].meta["commands"] == ["start here", "go here", "close your hand", "end here"]
    # The raw segment holds exactly the box's points (the table points lie outside the box + margin).
    raw = store.keyframe_data(demos[0].meta["store_id"])
    assert len(raw) == 4 and raw[0]["object_xyz"].shape == (len(box_points(obj)), 3)
    assert (raw[0]["object_rgb"] == [200, 30, 30]).all()
    np.testing.assert_allclose(raw[0]["box_size"], BOX_SIZE)


def test_goal_only_demonstration_has_no_actions_and_mode_resets():
    world, store, s = make()
    run(s, [BEGIN, NEW, WATCH, START, GO, END])
    assert s.mode.value == "kinesthetic"  # the default again for the next demonstration
    run(s, [START, END])
    kinds = [d["kind"] for d in store.list_demos()]
    assert kinds == ["goal_only", "kinesthetic"]
    demos = store.to_demoset("ann", "touch")
    assert all(kf.action is None for kf in demos[0].keyframes) and demos[0].n_keyframes == 3
    assert all(kf.action is not None for kf in demos[1].keyframes)
    assert all(kf.goal.shape == (43,) for d in demos for kf in d.keyframes)


def test_perception_failure_records_no_half_keyframe():
    world, store, s = make()
    run(s, [BEGIN, NEW])
    world.fail_perception = True
    fb = s.handle(START)
    assert not fb.ok and "no object" in fb.message and s.state.value == "ready" and s.keyframes == []
    world.fail_perception = False
    run(s, [START])
    world.fail_perception = True
    for cmd in (GO, END, CLOSE):
        fb = s.handle(cmd)
        assert not fb.ok and s.state.value == "demonstrating" and len(s.keyframes) == 1
    assert world.hand_closed and "hand closed, but keyframe not recorded" in fb.message
    world.fail_perception = False
    run(s, [END])
    assert [d["n_keyframes"] for d in store.list_demos()] == [2]


def test_new_skill_moves_through_the_list_then_refuses():
    _, store, s = make(skills=("touch", "pour"))
    run(s, [BEGIN, NEW, START, END, NEW, START, GO, END])
    assert s.skill == "pour"
    fb = s.handle(NEW)
    assert not fb.ok and s.skill == "pour"
    assert store.count_demos("ann", "touch") == 1 and store.count_demos("ann", "pour") == 1


def test_learn_and_try_use_only_this_skills_complete_demos():
    learned, tried = [], []

    def learner(demos):
        learned.append(demos)
        return "model"

    def trier(skill, robot, camera, perceive, near=None, **options):
        tried.append(skill)
        # The learner gave no keylfd Skill: no progress thresholds, early stop off, the default 3 tries.
        assert options["tries"] == 3 and options["progress"] is None
        assert "early stop off" in options["early_stop_note"]
        return "success"

    _, store, s = make(skills=("touch", "pour"), learner=learner, trier=trier)
    run(s, [BEGIN, NEW])
    fb = s.handle(LEARN)
    assert not fb.ok and "no complete demonstration" in fb.message
    run(s, [START, GO, END, WATCH, START, END, LEARN])
    assert len(learned[-1]) == 2 and learned[-1].skills == ["touch"]
    run(s, [NEW, START, GO])
    assert not s.handle(TRY).ok  # demonstrating
    s.handle(END)
    fb = s.handle(TRY)
    assert not fb.ok and "not learned" in fb.message  # pour is not learned yet
    run(s, [LEARN, TRY])
    assert len(learned[-1]) == 1 and learned[-1].skills == ["pour"]
    assert tried == ["model"] and "success" in s.handle(TRY).message


def test_close_abandons_demo_in_progress():
    _, store, s = make()
    run(s, [BEGIN, NEW, START, END, START, GO])
    s.close()
    assert [d["status"] for d in store.list_demos()] == ["complete", "abandoned"]
    assert len(store.to_demoset()) == 1


def test_random_command_sequences_never_corrupt_data():
    rng = random.Random(7)
    world, store, s = make(learner=lambda demos: demos, trier=lambda *a, **kw: "ok")
    expected_kf: list[int] = []
    counting = None
    for _ in range(600):
        world.fail_perception = rng.random() < 0.15
        world.ee = world.ee + np.array([*(rng.uniform(-0.01, 0.01) for _ in range(3)), 0, 0, 0, 0])
        text = rng.choice(ALL + ("hello robot", ""))
        before = len(s.keyframes)
        was_demo = s.state.value == "demonstrating"
        fb = s.handle(text)
        assert isinstance(fb.ok, bool) and fb.state == s.state.value
        if fb.ok and text == START:
            counting = 1
        elif fb.ok and was_demo and len(s.keyframes) == before + 1:
            counting += 1
        elif fb.ok and text == END:
            expected_kf.append(counting + 1)
    demos = [d for d in store.list_demos() if d["complete"]]
    assert len(demos) >= 5, "the random walk should complete a few demonstrations"
    assert [d["n_keyframes"] for d in demos] == expected_kf
    pending = [d for d in store.list_demos() if d["status"] == "pending"]
    assert len(pending) == (1 if s.state.value == "demonstrating" else 0)
    for d in store.to_demoset():
        assert all((kf.action is None) == (d.kind == "goal_only") for kf in d.keyframes)


def test_abandon_discards_the_demo_in_progress_only():
    _, store, s = make()
    assert not s.abandon("nothing to abandon").ok
    run(s, [BEGIN, NEW, START, GO, END, WATCH, START, GO])
    fb = s.abandon("the box fell over")
    assert fb.ok and s.state.value == "ready" and s.mode.value == "kinesthetic" and s.keyframes == []
    assert [d["status"] for d in store.list_demos()] == ["complete", "abandoned"]
    assert store.events()[-1]["message"] == "demonstration abandoned: the box fell over"
    run(s, [START, END])
    assert len(store.to_demoset()) == 2
