import json
import zipfile

import numpy as np
import pytest

from keylfd.data.demonstration import DemoSet, Demonstration, Keyframe
from keylfd.errors import DataError, FormatError, InvalidChoiceError, KeylfdError
from keylfd.data.synthetic import synthetic_demoset

POSE = np.array([0.1, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0])


def test_keyframe_validation():
    with pytest.raises(DataError, match="goal"):
        Keyframe(POSE, np.array([]))
    with pytest.raises(DataError, match="feature 1"):
        Keyframe(POSE, np.array([0.0, np.nan]))
    with pytest.raises(DataError, match="norm"):
        Keyframe(np.array([0, 0, 0, 0.5, 0, 0, 0]), np.zeros(3))
    with pytest.raises(DataError, match="zero|norm"):
        Keyframe(np.zeros(7), np.zeros(3))
    with pytest.raises(DataError, match="NaN"):
        Keyframe(np.array([np.inf, 0, 0, 1, 0, 0, 0]), np.zeros(3))


def test_demonstration_validation():
    with pytest.raises(DataError, match="at least one keyframe"):
        Demonstration(())
    with pytest.raises(InvalidChoiceError, match="kinesthetic"):
        Demonstration((Keyframe(POSE, np.zeros(2)),), kind="teleop")
    with pytest.raises(DataError, match="keyframe 1: goal has dimension 3"):
        Demonstration((Keyframe(POSE, np.zeros(2)), Keyframe(POSE, np.zeros(3))))
    with pytest.raises(DataError, match="keyframe 0: a kinesthetic"):
        Demonstration((Keyframe(None, np.zeros(2)),))
    with pytest.raises(DataError, match="goal-only demonstration has no action"):
        Demonstration((Keyframe(POSE, np.zeros(2)),), kind="goal_only")


def test_demoset_sequences_all_and_reduced():
    demos = synthetic_demoset(n_kinesthetic=4, n_goal_only=2)
    assert len(demos.action_sequences()) == 4
    assert len(demos.goal_sequences()) == 6
    assert len(demos.goal_sequences(include_goal_only=False)) == 4
    assert all(a.shape[1] == 7 for a in demos.action_sequences())


def test_demoset_rejects_empty_and_mixed_dims():
    with pytest.raises(DataError, match="empty"):
        DemoSet([])
    a = Demonstration.from_arrays(np.zeros((2, 3)), np.tile(POSE, (2, 1)))
    b = Demonstration.from_arrays(np.zeros((2, 4)), np.tile(POSE, (2, 1)))
    with pytest.raises(DataError, match="demonstration 1: goal dimension 4"):
        DemoSet([a, b])


def test_save_load_round_trip(tmp_path):
    demos = synthetic_demoset()
    demos = DemoSet(list(demos) + [Demonstration.from_arrays(np.ones((2, 43)), np.tile(POSE, (2, 1)),
                                                              object_pose=POSE, meta={"note": "x"})])
    path = demos.save(tmp_path / "d.npz")
    back = DemoSet.load(path)
    assert len(back) == len(demos)
    for a, b in zip(demos, back):
        assert a.kind == b.kind and a.teacher == b.teacher and a.skill == b.skill and a.meta == b.meta
        np.testing.assert_array_equal(a.goals(), b.goals())
        if a.kind == "kinesthetic":
            np.testing.assert_array_equal(a.actions(), b.actions())
    np.testing.assert_array_equal(back[-1].object_pose, POSE)
    assert not list(tmp_path.glob(".*tmp")), "no temporary file left behind"


def test_load_rejects_truncated_edited_and_foreign(tmp_path):
    path = synthetic_demoset().save(tmp_path / "d.npz")
    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(FormatError, match="trunc.npz"):
        DemoSet.load(tmp_path / "trunc.npz")

    # Edited: change one goal value but keep the manifest.
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["goal_0"] = arrays["goal_0"] + 1.0
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(FormatError, match="edited"):
        DemoSet.load(tmp_path / "edited.npz")

    # Another format version.
    manifest = json.loads(str(arrays["manifest"]))
    manifest["version"] = 99
    arrays["manifest"] = np.array(json.dumps(manifest))
    arrays["goal_0"] = arrays["goal_0"] - 1.0
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(FormatError, match="version 99"):
        DemoSet.load(tmp_path / "v99.npz")

    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(FormatError, match="manifest"):
        DemoSet.load(tmp_path / "foreign.npz")
    with pytest.raises(FormatError, match="no such file"):
        DemoSet.load(tmp_path / "missing.npz")
    assert zipfile.is_zipfile(path)


def test_load_validates_fields(tmp_path):
    path = synthetic_demoset().save(tmp_path / "d.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    manifest = json.loads(str(arrays.pop("manifest")))
    # A non-unit quaternion with a valid checksum: the field check still catches it.
    arrays["action_2"] = arrays["action_2"].copy()
    arrays["action_2"][1, 3:] = [0.2, 0.0, 0.0, 0.0]
    from keylfd.data.container import write_container

    manifest.pop("format"), manifest.pop("version"), manifest.pop("sha256")
    write_container(tmp_path / "bad.npz", "keylfd.demoset", 1, manifest, arrays)
    with pytest.raises(FormatError, match="demonstration 2.*norm"):
        DemoSet.load(tmp_path / "bad.npz")
    assert issubclass(FormatError, KeylfdError)


def test_save_failure_leaves_old_file(tmp_path, monkeypatch):
    path = synthetic_demoset(seed=1).save(tmp_path / "d.npz")
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        synthetic_demoset(seed=2).save(path)
    assert path.read_bytes() == before
    assert not list(tmp_path.glob(".*tmp"))
