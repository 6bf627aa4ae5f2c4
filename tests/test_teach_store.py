"""The SQLite session store: round trip, versions, crash safety (kill -9), the sessions CLI."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from _teach_fakes import FakeWorld, box_pose

from keylfd.cli import main
from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, FormatError
from keylfd.perception.features import CENTROID, YAW
from keylfd.perception.sequence import relative_features
from keylfd.teach.session import Session
from keylfd.teach.store import SCHEMA_VERSION, Store

TESTS = Path(__file__).parent
DEMO = ["start here", "go here", "close your hand", "end here"]


def teach(store, world, teacher="ann", skill="close_box", plan=(("kin", 4), ("goal", 3), ("kin", 2))):
    """Give demonstrations; returns the goal vectors perception produced, per demonstration."""
    s = Session(world, world, store, teacher=teacher, skills=(skill,), perceive=world.perceive)
    assert s.handle("let's begin the experiment").ok and s.handle("let's learn a new skill").ok
    goals = []
    for j, (kind, n) in enumerate(plan):
        if kind == "goal":
            assert s.handle("watch me do it").ok
        goals.append([])
        for i in range(n):
            world.box = box_pose(0.5 + 0.01 * i, 0.02 * j, 10.0 * i)
            world.ee = world.ee + np.array([0.01, 0.0, -0.01, 0, 0, 0, 0])
            goals[-1].append((world.perceive(world.capture().cloud).features, world.box.copy()))
            cmd = "start here" if i == 0 else "end here" if i == n - 1 else "go here"
            assert s.handle(cmd).ok
    return goals


def test_round_trip_through_file_and_export(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    with Store(db) as store:
        goals = teach(store, FakeWorld())
    with Store(db) as store:
        assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        demos = store.to_demoset(teacher="ann", skill="close_box")
        raw = store.keyframe_data(demos[1].meta["store_id"])
    assert [d.kind for d in demos] == ["kinesthetic", "goal_only", "kinesthetic"]
    for d, g in zip(demos, goals):
        # Stored goal keyframes have centroid and yaw relative to the first keyframe's box (Sec. 5.1).
        boxes = np.array([b for _, b in g])
        expected = relative_features(np.array([f for f, _ in g]), boxes, boxes[0])
        expected[0, CENTROID], expected[0, YAW] = 0.0, 0.0
        np.testing.assert_allclose(d.goals(), expected, atol=1e-12)
        assert np.abs(d.goals()[1:, CENTROID]).max() > 0.005  # the box moved between keyframes
    assert raw[0]["object_rgb"].dtype == np.uint8 and "action" not in raw[0]
    with pytest.raises(DataError, match="no complete demonstration"):
        Store(db).to_demoset(teacher="nobody")

    assert main(["sessions", "list", str(db), "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["teacher"], r["skill"], r["kind"], r["n_keyframes"], r["complete"]) for r in rows] == [
        ("ann", "close_box", "kinesthetic", 4, True), ("ann", "close_box", "goal_only", 3, True),
        ("ann", "close_box", "kinesthetic", 2, True)]
    out = tmp_path / "demos.npz"
    assert main(["sessions", "export", str(db), "--teacher", "ann", "--skill", "close_box", "-o",
                 str(out)]) == 0
    loaded = DemoSet.load(out)
    assert len(loaded) == 3
    for a, b in zip(loaded, demos):
        np.testing.assert_array_equal(a.goals(), b.goals())
        if a.kind == "kinesthetic":
            np.testing.assert_allclose(a.actions(), b.actions(), atol=1e-12)
        np.testing.assert_allclose(a.object_pose, b.object_pose)
    assert main(["sessions", "export", str(db), "--skill", "pour", "-o", str(out)]) == 2


def test_other_formats_are_rejected(tmp_path):
    other = tmp_path / "v99.sqlite"
    con = sqlite3.connect(other)
    con.execute("PRAGMA user_version = 99")
    con.close()
    with pytest.raises(FormatError, match="version 99"):
        Store(other)
    foreign = tmp_path / "foreign.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (x)")
    con.close()
    with pytest.raises(FormatError, match="version 0"):
        Store(foreign)
    text = tmp_path / "notes.sqlite"
    text.write_text("hello, this is not a database at all " * 50)
    with pytest.raises(FormatError, match="not a keylfd session store"):
        Store(text)
    assert main(["sessions", "list", str(tmp_path / "missing.sqlite")]) == 2


def test_corrupt_keyframe_blob_is_a_format_error(tmp_path):
    db = tmp_path / "s.sqlite"
    with Store(db) as store:
        teach(store, FakeWorld(), plan=(("kin", 2), ("kin", 2)))
        store.db.execute("UPDATE keyframes SET data = ? WHERE demo_id = 1 AND idx = 0", (b"garbage",))
        with pytest.raises(FormatError, match="demonstration 1 keyframe 0"):
            store.to_demoset()


SCRIPT = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {tests!r})
    from _teach_fakes import FakeWorld
    from keylfd.teach.session import Session
    from keylfd.teach.store import Store
    world = FakeWorld()
    s = Session(world, world, Store({db!r}), teacher="bob", skills=("close_box",), perceive=world.perceive)
    for c in ["let's begin the experiment", "let's learn a new skill"]:
        assert s.handle(c).ok
    for demo in range(3):
        for c in {demo!r}:
            if demo == 2 and c == "end here":
                print("MARKER", flush=True)
                time.sleep(600)
            assert s.handle(c).ok, c
""")


def test_kill_9_loses_only_the_demonstration_in_progress(tmp_path):
    db = tmp_path / "crash.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(tests=str(TESTS), db=str(db), demo=DEMO)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == "MARKER", proc.stderr.read()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    with Store(db, recover=False) as store:  # as the crash left it
        assert [d["status"] for d in store.list_demos()] == ["complete", "complete", "pending"]
    with Store(db) as store:
        assert store.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        demos = store.list_demos()
        assert [(d["status"], d["n_keyframes"]) for d in demos] == [("complete", 4), ("complete", 4),
                                                                     ("abandoned", 0)]
        assert store.db.execute("SELECT count(*) FROM keyframes").fetchone()[0] == 8
        learnable = store.to_demoset()
        assert len(learnable) == 2 and all(d.n_keyframes == 4 for d in learnable)


def _digest(path):
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_read_only_opening_changes_no_byte(tmp_path):
    db = tmp_path / "s.sqlite"
    with Store(db) as store:
        teach(store, FakeWorld(), plan=(("kin", 2), ("kin", 3)))
    before = _digest(db)
    with Store.open_readonly(db) as store:
        assert len(store.to_demoset()) == 2 and len(store.list_demos()) == 2
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            store.db.execute("UPDATE demonstrations SET status = 'abandoned'")
    assert _digest(db) == before
    assert main(["sessions", "list", str(db)]) == 0
    assert main(["sessions", "export", str(db), "-o", str(tmp_path / "d.npz")]) == 0
    assert _digest(db) == before and len(DemoSet.load(tmp_path / "d.npz")) == 2
    assert main(["sessions", "export", str(db), "-o", str(db)]) == 2  # would replace the store
    (tmp_path / "alias.npz").symlink_to(db)
    assert main(["sessions", "export", str(db), "-o", str(tmp_path / "alias.npz")]) == 2
    assert _digest(db) == before


def test_read_only_opening_sees_what_a_live_teaching_process_committed(tmp_path):
    db = tmp_path / "s.sqlite"
    writer = Store(db)  # open (WAL, not checkpointed) while the reader reads
    teach(writer, FakeWorld(), plan=(("kin", 2), ("kin", 2)))
    with Store.open_readonly(db) as reader:
        assert sum(d["complete"] for d in reader.list_demos()) == 2
    writer.close()


@pytest.mark.parametrize("content", ["foreign", "empty", "v99", "text", "missing_table"])
def test_read_only_opening_refuses_other_files_untouched(tmp_path, content):
    path = tmp_path / "x.sqlite"
    if content == "foreign":
        con = sqlite3.connect(path)
        con.execute("CREATE TABLE t (x)")
        con.commit()
        con.close()
    elif content == "empty":
        path.write_bytes(b"")
    elif content == "v99":
        con = sqlite3.connect(path)
        con.execute("PRAGMA user_version = 99")
        con.execute("CREATE TABLE t (x)")
        con.commit()
        con.close()
    elif content == "text":
        path.write_text("no database " * 200)
    else:
        with Store(path) as store:
            store.db.execute("DROP TABLE events")
    before = _digest(path)
    with pytest.raises(FormatError, match="not a keylfd session store"):
        Store.open_readonly(path)
    assert _digest(path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.sqlite"]  # no journal, no -wal / -shm left


def test_a_damaged_store_is_one_format_error(tmp_path):
    db = tmp_path / "s.sqlite"
    with Store(db) as store:
        teach(store, FakeWorld(), plan=(("kin", 2), ("kin", 2)))
    data = bytearray(db.read_bytes())
    page = 4096
    rng = np.random.default_rng(0)
    failures = 0
    for trial in range(20):
        damaged = bytearray(data)
        for i in rng.integers(page, len(damaged), size=50):  # leave the header page, hit the tables
            damaged[i] ^= 0xFF
        path = tmp_path / f"d{trial}.sqlite"
        path.write_bytes(bytes(damaged))
        try:
            with Store.open_readonly(path) as store:
                store.list_demos()
                store.to_demoset()
        except (FormatError, DataError):
            failures += 1
        assert path.read_bytes() == bytes(damaged)
    assert failures > 0  # the damage is found (no sqlite3 or numpy exception escapes)


def test_absorb_copies_sessions_in_one_transaction(tmp_path, monkeypatch):
    staged = Store(":memory:")
    teach(staged, FakeWorld(), teacher="cy", plan=(("kin", 3), ("goal", 2)))
    db = tmp_path / "t.sqlite"
    with Store(db) as target:
        teach(target, FakeWorld(), plan=(("kin", 2), ("kin", 2)))
        before = (target.list_demos(), len(target.events()))
        calls = []

        def failing(table, name, real=Store._id):
            calls.append(table)
            if len(calls) > 2:  # the session and events are in, the first demonstration is not
                raise RuntimeError("disk full")
            return real(target, table, name)

        monkeypatch.setattr(target, "_id", failing)
        with pytest.raises(RuntimeError):
            target.absorb(staged)
        assert (target.list_demos(), len(target.events())) == before  # rolled back whole
        monkeypatch.undo()
        ids = target.absorb(staged)
        assert [d["id"] for d in target.list_demos()][-2:] == ids
        np.testing.assert_array_equal(target.to_demoset(teacher="cy")[0].goals(),
                                      staged.to_demoset(teacher="cy")[0].goals())
        assert len(target.events()) == before[1] + len(staged.events())


def test_outcome_and_reason_are_stored_and_old_stores_still_load(tmp_path):
    """A store written before the outcome / reason columns opens, reads None, and takes them on when
    written."""
    world = FakeWorld()
    path = tmp_path / "s.sqlite"
    with Store(path) as store:
        teach(store, world, plan=(("kin", 2), ("kin", 2)))
    db = sqlite3.connect(path)  # make it an old store: the demonstrations table without the two columns
    db.executescript("ALTER TABLE demonstrations DROP COLUMN outcome; "
                     "ALTER TABLE demonstrations DROP COLUMN reason;")
    db.close()
    with Store(path, recover=False) as store:
        first, second = store.list_demos()
        assert first["outcome"] is None and first["reason"] is None and first["complete"]
        assert len(store.to_demoset()) == 2
        store.set_outcome(first["id"], {"success": True, "quantities": {"lid_angle_deg": 1.5}})
        store.retract_demo(second["id"], "redone: the teacher saw the lid still open")
        with pytest.raises(DataError, match="only a complete one"):
            store.retract_demo(second["id"], "again")
        with pytest.raises(DataError, match="not JSON"):
            store.set_outcome(first["id"], {"x": float("nan")})
    with Store(path, recover=False) as store:
        first, second = store.list_demos()
        assert first["outcome"] == {"success": True, "quantities": {"lid_angle_deg": 1.5}}
        assert second["status"] == "abandoned" and second["reason"].startswith("redone:")
        (kept,) = store.to_demoset()
        assert kept.meta["outcome"]["success"] is True
