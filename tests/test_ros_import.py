"""ROS bags in: a live teaching session on the simulator, recorded as bags, imported, learned from.

One scripted session (two kinesthetic demonstrations and a goal-only one, 9 keyframes) runs
live into a session store while :class:`_ros_bags.Recorder` keeps what a ROS driver would have
published.  Written as a ROS 1 bag, a ROS 2 sqlite3 bag and a ROS 2 mcap bag by rosbags' own
writers and imported, it must give the live session's demonstrations and, learned with the
same seed, the live session's skill.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator (sim extra) renders the recorded frames")
pytest.importorskip("rosbags", reason="the ros extra reads and writes the bags")

from _ros_bags import NEAR, START_NS, Style, live_session, write_bag

from keylfd.perception.features import FEATURE_NAMES
from keylfd.ros.importer import ImportOptions, Topics, import_bags
from keylfd.skill import Skill
from keylfd.teach.store import Store

#: By default the live session (tests/_ros_bags.py, once per process) runs with its import from a ROS 1 bag
#: (the image path end to end) and the monitoring of an execution bag; the other formats and the import's
#: edge cases are their slower variants (-m slow).
slow = pytest.mark.slow

MASK = Topics(self_mask="/keylfd/self_mask")


@pytest.fixture(scope="module")
def live():
    return live_session()


def _import(live, tmp_path, fmt, style=Style(), topics=MASK, **opts):
    rec = live[0]
    bag = write_bag(rec, tmp_path / f"rec.{'bag' if fmt == 'ros1' else fmt}", fmt, style)
    db = tmp_path / "imported.sqlite"
    report = import_bags([bag], db, teacher="ann", skill="close_box",
                         options=ImportOptions(topics=topics, near=NEAR, **opts))
    with Store(db, recover=False) as store:
        return report, store.to_demoset(teacher="ann", skill="close_box"), store.keyframe_data(1)


def _same_skill(a: Skill, b: Skill, rtol: float) -> None:
    for ma, mb in ((a.action_model, b.action_model), (a.goal_model, b.goal_model)):
        assert ma.n_states == mb.n_states
        for attr in ("startprob_", "endprob_", "transmat_", "means_", "covars_"):
            np.testing.assert_allclose(getattr(ma, attr), getattr(mb, attr), rtol=rtol, atol=rtol)


CASES = {
    # ROS 1 with bgr8 colour and the end effector in /tf; ROS 2 sqlite3 plain; ROS 2 mcap with PNG colour.
    "ros1": (Style(color="bgr8", ee="tf"), MASK, {"ee_frame": "tool0", "base_frame": "base_link"}),
    "sqlite3": (Style(), MASK, {}),
    "mcap": (Style(color="png"),
             Topics(self_mask="/keylfd/self_mask", color="/camera/color/image_raw/compressed"), {}),
}


@pytest.mark.parametrize("fmt", [f if f == "ros1" else pytest.param(f, marks=slow) for f in CASES])
def test_imported_session_learns_what_the_live_one_did(live, tmp_path, fmt):
    rec, live_demos, _ = live
    style, topics, opts = CASES[fmt]
    report, demos, raw = _import(live, tmp_path, fmt, style, topics, **opts)
    assert report.source == "images" and report.n_keyframes == 9
    assert report.skipped == ("'learn' at " + f"{(rec.commands[-1][0] - START_NS) * 1e-9:.3f} s",)
    assert ([d.kind for d in demos] == [d.kind for d in live_demos]
            == ["kinesthetic", "kinesthetic", "goal_only"])
    assert [d.meta["commands"] for d in demos] == [d.meta["commands"] for d in live_demos]
    for d, e in zip(demos, live_demos):
        # The same frames through the same perception: equal up to the camera pose's trip through a
        # quaternion in /tf_static (round-off, 1e-16) -- far below anything perception resolves.
        np.testing.assert_allclose(d.goals(), e.goals(), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(d.object_pose, e.object_pose, atol=1e-9)
        if d.kind == "kinesthetic":
            np.testing.assert_allclose(d.actions(), e.actions(), atol=1e-9)
    with Store(live[2], recover=False) as store:
        live_raw = store.keyframe_data(1)
    assert [k["time"] for k in raw] == [k["time"] for k in live_raw]  # keyframes keep the recording's times
    np.testing.assert_allclose(raw[1]["object_xyz"], live_raw[1]["object_xyz"], atol=1e-6)
    if fmt == "sqlite3":  # learning is the expensive part: once is enough to show it follows
        _same_skill(Skill.learn(demos, restarts=2, random_state=0),
                    Skill.learn(live_demos, restarts=2, random_state=0), rtol=1e-6)


@slow
def test_millimetre_depth_changes_the_goals_only_within_its_quantisation(live, tmp_path):
    """16UC1 depth rounds every point by up to 0.5 mm along its ray; the goals move by about that much.

    Tolerances per feature group (measured when written, at another seed: centroid / sides / z
    <= 0.45 mm, yaw 0.0007 rad, histogram bins <= 3.8 points):

    * centroid, box sides, volume-like geometry: 1.5 mm / matching units -- boxes fitted to points
      each moved <= 0.5 mm, on a table plane fitted to such points;
    * yaw 0.01 rad: 0.5 mm across a box side of about 10 cm is 0.005 rad;
    * the 27 histogram bins (percent of the object's points): 6 points -- a point's normal comes
      from neighbours a few mm away, so 0.5 mm steps tilt it across bin borders; over thousands of
      points that moves a few percent between neighbouring bins;
    * mean colour 0.5 of 255 and the point count 0.5 %: a pixel rounded to 0 mm drops out.

    Actions (ee pose in the perceived box frame): 1.5 mm, as the box.
    """
    _, live_demos, _ = live
    _, demos, _ = _import(live, tmp_path, "sqlite3", Style(depth="16UC1"))
    names = list(FEATURE_NAMES)
    groups = {
        "geometry": ([names.index(n) for n in ("centroid_x", "centroid_y", "centroid_z", "side_x", "side_y",
                                                "side_z")], 1.5e-3),
        "yaw": ([names.index("yaw")], 0.01),
        "histograms": ([i for i, n in enumerate(names) if "_bin" in n], 6.0),
        "colour": ([names.index(n) for n in ("mean_r", "mean_g", "mean_b")], 0.5),
    }
    changed = 0.0
    for d, e in zip(demos, live_demos):
        diff = np.abs(d.goals() - e.goals())
        changed = max(changed, diff.max())
        for group, (idx, tol) in groups.items():
            assert diff[:, idx].max() < tol, (group, diff[:, idx].max())
        rel = np.abs(d.goals()[:, names.index("n_points")] / e.goals()[:, names.index("n_points")] - 1)
        assert rel.max() < 0.005
        if d.kind == "kinesthetic":
            np.testing.assert_allclose(d.actions()[:, :3], e.actions()[:, :3], atol=1.5e-3)
    assert changed > 0  # the depth did change what perception saw


@slow
def test_export_of_the_live_session_imports_back_the_same(live, tmp_path):
    from keylfd.ros.exporter import export_bag

    _, live_demos, db = live
    with Store(db, recover=False) as store:
        export_bag(store, tmp_path / "out", teacher="ann", skill="close_box")
    report = import_bags([tmp_path / "out"], tmp_path / "back.sqlite", teacher="ann", skill="close_box")
    assert report.source == "percepts" and report.n_keyframes == 9
    with Store(tmp_path / "back.sqlite", recover=False) as store:
        demos = store.to_demoset(teacher="ann", skill="close_box")
    for d, e in zip(demos, live_demos, strict=True):
        assert d.kind == e.kind and d.meta["commands"] == e.meta["commands"]
        np.testing.assert_array_equal(d.goals(), e.goals())
        if d.kind == "kinesthetic":
            np.testing.assert_array_equal(d.actions(), e.actions())


def test_an_execution_bag_without_commands_is_monitored(live, tmp_path, capsys):
    """--keyframes-at, --goal-only, --camera-pose and --observations: the README's monitoring recipe."""
    from _ros_bags import Msgs, messages
    from rosbags.typesys import Stores, get_typestore

    from keylfd.execution import poses
    from keylfd.cli import main
    from keylfd.cli.core import load_observations

    rec, live_demos, db = live
    rows = [r for r in messages(rec, Msgs(get_typestore(Stores.ROS2_HUMBLE), False), Style())
            if r[1] not in ("command", "tf_static")]
    bag = write_bag(rec, tmp_path / "exec", "sqlite3", rows=rows)
    goal_only = [t for t, c in rec.commands if c in ("start here", "go here", "end here")][-3:]
    at = [f"{(t - rows[0][0]) * 1e-9:.9f}" for t in goal_only]  # seconds from the bag's first message
    cam = [f"{v:.17g}" for v in poses.pose_from_matrix(rec.camera_pose)]
    obs = tmp_path / "obs.npz"
    args = ["import", str(bag), "--observations", str(obs), "--teacher", "ann", "--skill", "close_box",
            "--keyframes-at", *at, "--goal-only", "--camera-pose", *cam, "--mask-topic", "/keylfd/self_mask",
            "--near", *map(str, NEAR)]
    assert main(args) == 0, capsys.readouterr().err
    np.testing.assert_allclose(load_observations(str(obs)), live_demos[2].goals(), atol=1e-9)
    with np.load(obs, allow_pickle=False) as z:
        np.testing.assert_allclose(z["object_pose"], live_demos[2].object_pose, atol=1e-9)  # for keylfd plan
    assert "object pose (robot frame) " + " ".join(f"{v:.4f}" for v in live_demos[2].object_pose) in \
        capsys.readouterr().out
    skill = Skill.learn(live_demos, restarts=1, random_state=0).save(tmp_path / "skill.npz")
    capsys.readouterr()
    assert main(["monitor", str(skill), str(obs), "--json"]) == 0
    assert '"success"' in capsys.readouterr().out


@slow
def test_a_ros1_recording_split_over_several_bag_files(live, tmp_path):
    """rosbag record --split, or the camera on another machine: several .bag files are one recording."""
    from _ros_bags import Msgs, messages
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    rec, live_demos, _ = live
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    rows = messages(rec, Msgs(ts, True), Style())
    camera = ("color", "depth", "info", "mask")
    a = write_bag(rec, tmp_path / "robot.bag", "ros1", rows=[r for r in rows if r[1] not in camera])
    b = write_bag(rec, tmp_path / "camera.bag", "ros1", rows=[r for r in rows if r[1] in camera])
    import_bags([a, b], tmp_path / "s.sqlite", teacher="ann", skill="close_box",
                options=ImportOptions(topics=MASK, near=NEAR))
    with Store(tmp_path / "s.sqlite", recover=False) as store:
        demos = store.to_demoset(teacher="ann", skill="close_box")
    for d, e in zip(demos, live_demos, strict=True):
        np.testing.assert_allclose(d.goals(), e.goals(), rtol=1e-9, atol=1e-9)


@slow
def test_frames_logged_later_than_stamped_are_found_by_their_stamps(live, tmp_path):
    """A driver's frames reach the recorder 0.3 s after the camera stamped them (header stamps rule)."""
    from _ros_bags import Msgs, messages
    from rosbags.typesys import Stores, get_typestore

    rec, live_demos, _ = live
    lag = 300_000_000
    rows = [(t + lag if k in ("color", "depth", "info", "mask") else t, k, m)
            for t, k, m in messages(rec, Msgs(get_typestore(Stores.ROS2_HUMBLE), False), Style())]
    bag = write_bag(rec, tmp_path / "lag", "mcap", rows=sorted(rows, key=lambda r: r[0]))
    import_bags([bag], tmp_path / "s.sqlite", teacher="ann", skill="close_box",
                options=ImportOptions(topics=MASK, near=NEAR))
    with Store(tmp_path / "s.sqlite", recover=False) as store:
        demos = store.to_demoset(teacher="ann", skill="close_box")
    for d, e in zip(demos, live_demos, strict=True):
        np.testing.assert_allclose(d.goals(), e.goals(), rtol=1e-9, atol=1e-9)
