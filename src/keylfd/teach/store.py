"""The session store: teachers, skills, demonstrations and their keyframes in one SQLite file.

Durability
----------
* WAL journal with ``synchronous=FULL``: every commit is fsynced, so a
  committed demonstration survives a power loss or OS crash, not only a killed
  process (WAL + NORMAL would survive ``kill -9`` but could lose the last
  commits on power loss).  Commits are rare (one per command, a few per
  minute, and one per demonstration), so the fsync costs nothing noticeable,
  while a lost demonstration costs a teacher minutes of work.
* A demonstration is committed atomically at "end here": one transaction
  writes all its keyframes and marks its row ``complete``.  Keyframes in
  progress live in memory only; at "start here" a row with status
  ``pending`` is committed so that an interrupted demonstration leaves a
  trace.  When a store is opened for teaching, pending rows of sessions whose
  process is gone (same host, pid not running) become ``abandoned``.  Only
  ``complete`` demonstrations are ever returned for learning.

Keyframe data (goal vector, action pose, end-effector and box pose, box size,
the raw object points and colours) is stored per keyframe as one
``np.savez_compressed`` BLOB and read back with ``allow_pickle=False``.
The schema version is ``PRAGMA user_version``; another version is a FormatError.

The columns ``outcome`` and ``reason`` of ``demonstrations`` came later within version 1: see
:mod:`keylfd.teach.store_schema`.
"""

from __future__ import annotations

import functools
import json
import os
import socket
import sqlite3
import time
import urllib.parse
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from keylfd.errors import DataError, FormatError, KeylfdError
from keylfd.teach.store_schema import SCHEMA, SCHEMA_VERSION, TABLES, pack_keyframe, unpack_keyframe

if TYPE_CHECKING:  # capture loads perception and the robot interfaces: reading a store needs neither
    from keylfd.teach.capture import CapturedKeyframe


def _reads(method):
    """A reading method whose damaged-file failures (SQLite errors, malformed rows) become one FormatError."""

    @functools.wraps(method)
    def wrapper(self: Store, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except KeylfdError:
            raise
        except (sqlite3.DatabaseError, KeyError, TypeError, ValueError) as err:
            raise FormatError(f"{self.path}: damaged session store ({type(err).__name__}: {err})") from None

    return wrapper


def _process_gone(pid: int, host: str) -> bool:
    if host != socket.gethostname():
        return False  # cannot tell; leave it pending rather than guess
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


class Store:
    """A SQLite session store.

    Parameters
    ----------
    path : str or path-like
        The database file (created if missing), or ``":memory:"``.
    recover : bool
        Mark pending demonstrations of dead teaching processes ``abandoned`` on opening
        (teaching front ends pass True; read-only tools leave the file untouched).
    readonly : bool
        Open an existing file read-only (SQLite ``mode=ro``; see :meth:`open_readonly`):
        what tools that only read a store (``learn``, ``sessions list/export``) use.

    Raises
    ------
    FormatError
        The file is no SQLite database, or one of another schema or version.
    """

    def __init__(self, path: str | os.PathLike, recover: bool = True, readonly: bool = False):
        self.path = str(path)
        self.readonly = bool(readonly)
        if self.readonly:
            self._open_readonly()
            return
        try:
            self.db = sqlite3.connect(self.path, isolation_level=None, timeout=10.0)
            self.db.execute("PRAGMA foreign_keys = ON")
            if self.path != ":memory:":
                self.db.execute("PRAGMA journal_mode = WAL")
            self.db.execute("PRAGMA synchronous = FULL")
            version = self.db.execute("PRAGMA user_version").fetchone()[0]
            tables = self.db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
        except sqlite3.DatabaseError as err:
            raise FormatError(f"{self.path}: not a keylfd session store ({err})") from None
        if version == 0 and tables == 0:
            with self._transaction():
                self._create()
        elif version != SCHEMA_VERSION:
            self.db.close()
            raise FormatError(f"{self.path}: session store schema version {version}, "
                              f"expected {SCHEMA_VERSION}")
        if recover:
            self.recover()

    @classmethod
    def open_readonly(cls, path: str | os.PathLike) -> Store:
        """Open an existing store for reading only: the file's bytes stay as they are.

        No journal-mode switch, no schema written into an empty file, no recovery;
        a file that is not a keylfd store is a FormatError and is left untouched.
        """
        return cls(path, recover=False, readonly=True)

    def _open_readonly(self) -> None:
        if not os.path.isfile(self.path):
            raise FormatError(f"{self.path}: no such session store")
        uri = "file:" + urllib.parse.quote(os.path.abspath(self.path)) + "?mode=ro"
        if not os.path.exists(self.path + "-wal"):
            # No writer has the file open (a teaching process keeps its -wal file while it runs): read it as
            # it is, without the -wal / -shm files a WAL reader would otherwise leave beside it.
            uri += "&immutable=1"
        try:
            self.db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=10.0)
        except sqlite3.DatabaseError as err:
            raise FormatError(f"{self.path}: not a keylfd session store ({err})") from None
        try:
            version = self.db.execute("PRAGMA user_version").fetchone()[0]
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as err:
            self.db.close()
            raise FormatError(f"{self.path}: not a keylfd session store ({err})") from None
        missing = set(TABLES) - tables
        if version != SCHEMA_VERSION or missing:
            self.db.close()
            what = "an empty file" if not tables and os.path.getsize(self.path) == 0 else (
                f"schema version {version}, expected {SCHEMA_VERSION}" if version != SCHEMA_VERSION
                else f"no table {', '.join(sorted(missing))}")
            raise FormatError(f"{self.path}: not a keylfd session store ({what})")

    def _create(self) -> None:
        for stmt in filter(str.strip, SCHEMA.split(";")):
            self.db.execute(stmt)
        self.db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def _transaction(self) -> _Tx:
        return _Tx(self.db)

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing ---------------------------------------------------------------------------
    def _id(self, table: str, name: str) -> int:
        self.db.execute(f"INSERT OR IGNORE INTO {table} (name) VALUES (?)", (name,))
        return int(self.db.execute(f"SELECT id FROM {table} WHERE name = ?", (name,)).fetchone()[0])

    def begin_session(self, teacher: str) -> int:
        """Register a teaching session of this process; returns its id."""
        with self._transaction():
            tid = self._id("teachers", teacher)
            cur = self.db.execute("INSERT INTO sessions (teacher_id, pid, host, started) VALUES (?, ?, ?, ?)",
                                  (tid, os.getpid(), socket.gethostname(), time.time()))
        return int(cur.lastrowid)

    def log_event(self, session_id: int, state_from: str, state_to: str, command: str | None,
                  ok: bool, message: str) -> None:
        with self._transaction():
            self.db.execute("INSERT INTO events (session_id, time, state_from, state_to, command, ok, "
                            "message) VALUES (?, ?, ?, ?, ?, ?, ?)",
                            (session_id, time.time(), state_from, state_to, command, int(ok), message))

    def start_demo(self, session_id: int, teacher: str, skill: str, kind: str) -> int:
        """Commit a ``pending`` demonstration row; returns its id."""
        with self._transaction():
            tid, sid = self._id("teachers", teacher), self._id("skills", skill)
            cur = self.db.execute(
                "INSERT INTO demonstrations (session_id, teacher_id, skill_id, kind, status, started) "
                "VALUES (?, ?, ?, ?, 'pending', ?)", (session_id, tid, sid, kind, time.time()))
        return int(cur.lastrowid)

    def commit_demo(self, demo_id: int, keyframes: Sequence[CapturedKeyframe]) -> None:
        """Write all keyframes of a pending demonstration and mark it complete, in one transaction."""
        if not keyframes:
            raise DataError(f"demonstration {demo_id}: no keyframes to commit")
        pose = json.dumps([float(v) for v in keyframes[0].box_pose])
        with self._transaction():
            row = self.db.execute("SELECT status FROM demonstrations WHERE id = ?", (demo_id,)).fetchone()
            if row is None or row[0] != "pending":
                raise DataError(f"demonstration {demo_id}: not pending (status {row and row[0]!r})")
            self.db.executemany(
                "INSERT INTO keyframes (demo_id, idx, command, time, data) VALUES (?, ?, ?, ?, ?)",
                [(demo_id, i, kf.command, kf.time, pack_keyframe(kf)) for i, kf in enumerate(keyframes)])
            self.db.execute("UPDATE demonstrations SET status = 'complete', n_keyframes = ?, "
                            "object_pose = ?, ended = ? WHERE id = ?",
                            (len(keyframes), pose, time.time(), demo_id))

    def abandon_demo(self, demo_id: int, reason: str | None = None) -> None:
        with self._transaction():
            self.db.execute("UPDATE demonstrations SET status = 'abandoned', ended = ? "
                            "WHERE id = ? AND status = 'pending'", (time.time(), demo_id))
        if reason is not None:
            self._set_column(demo_id, "reason", str(reason))

    def retract_demo(self, demo_id: int, reason: str) -> None:
        """Mark a complete demonstration abandoned after the fact (the teacher saw it fail), with the reason.

        Its keyframes stay in the file; it is never returned for learning again.
        """
        with self._transaction():
            row = self.db.execute("SELECT status FROM demonstrations WHERE id = ?", (demo_id,)).fetchone()
            if row is None or row[0] != "complete":
                raise DataError(f"demonstration {demo_id}: only a complete one can be retracted "
                                f"(status {row and row[0]!r})")
            self.db.execute("UPDATE demonstrations SET status = 'abandoned' WHERE id = ?", (demo_id,))
        self._set_column(demo_id, "reason", str(reason))

    def set_outcome(self, demo_id: int, outcome: Mapping[str, Any]) -> None:
        """Record what physically happened in a demonstration (JSON-serialisable mapping)."""
        try:
            text = json.dumps(dict(outcome), allow_nan=False)
        except (TypeError, ValueError) as err:
            raise DataError(f"demonstration {demo_id}: outcome is not JSON ({err})") from None
        self._set_column(demo_id, "outcome", text)

    def _columns(self) -> set[str]:
        return {r[1] for r in self.db.execute("PRAGMA table_info(demonstrations)").fetchall()}

    def _set_column(self, demo_id: int, column: str, value: str) -> None:
        with self._transaction():
            if column not in self._columns():  # a store written before the column existed
                self.db.execute(f"ALTER TABLE demonstrations ADD COLUMN {column} TEXT")
            cur = self.db.execute(f"UPDATE demonstrations SET {column} = ? WHERE id = ?", (value, demo_id))
            if cur.rowcount != 1:
                raise DataError(f"demonstration {demo_id}: no such demonstration")

    def absorb(self, other: Store) -> list[int]:
        """Copy every session of ``other`` (its demonstrations, keyframes and events) into this store.

        One transaction: either all of ``other`` is here afterwards or (on any error) nothing
        of it.  An importer stages a recording in a ``":memory:"`` store and absorbs it only
        when the whole recording went through.  Returns the new ids of the copied
        demonstrations, in order.
        """
        src = other.db
        ids: list[int] = []
        with self._transaction():
            for sid, teacher, pid, host, started in src.execute(
                    "SELECT s.id, t.name, s.pid, s.host, s.started FROM sessions s JOIN teachers t "
                    "ON s.teacher_id = t.id ORDER BY s.id").fetchall():
                new_sid = int(self.db.execute(
                    "INSERT INTO sessions (teacher_id, pid, host, started) VALUES (?, ?, ?, ?)",
                    (self._id("teachers", teacher), pid, host, started)).lastrowid)
                self.db.executemany(
                    "INSERT INTO events (session_id, time, state_from, state_to, command, ok, message) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    [(new_sid, *row) for row in src.execute(
                        "SELECT time, state_from, state_to, command, ok, message FROM events "
                        "WHERE session_id = ? ORDER BY id", (sid,))])
                for did, teacher, skill, *rest in src.execute(
                        "SELECT d.id, t.name, k.name, d.kind, d.status, d.n_keyframes, d.object_pose, "
                        "d.started, d.ended FROM demonstrations d JOIN teachers t ON d.teacher_id = t.id "
                        "JOIN skills k ON d.skill_id = k.id WHERE d.session_id = ? ORDER BY d.id",
                        (sid,)).fetchall():
                    new_did = int(self.db.execute(
                        "INSERT INTO demonstrations (session_id, teacher_id, skill_id, kind, status, "
                        "n_keyframes, object_pose, started, ended) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (new_sid, self._id("teachers", teacher), self._id("skills", skill), *rest)).lastrowid)
                    self.db.executemany(
                        "INSERT INTO keyframes (demo_id, idx, command, time, data) VALUES (?, ?, ?, ?, ?)",
                        [(new_did, *row) for row in src.execute(
                            "SELECT idx, command, time, data FROM keyframes WHERE demo_id = ? ORDER BY idx",
                            (did,))])
                    ids.append(new_did)
        return ids

    def recover(self) -> int:
        """Mark pending demonstrations of teaching processes that no longer run abandoned; returns how
        many."""
        rows = self.db.execute("SELECT d.id, s.pid, s.host FROM demonstrations d JOIN sessions s "
                               "ON d.session_id = s.id WHERE d.status = 'pending'").fetchall()
        gone = [r[0] for r in rows if _process_gone(r[1], r[2])]
        for demo_id in gone:
            self.abandon_demo(demo_id)
        return len(gone)

    # -- reading ---------------------------------------------------------------------------
    @_reads
    def list_demos(self) -> list[dict[str, Any]]:
        """Every demonstration: id, teacher, skill, kind, status, complete, n_keyframes, started, ended,
        outcome (dict or None) and reason (str or None)."""
        have = self._columns()
        extra = "".join(f", d.{c}" if c in have else ", NULL" for c in ("outcome", "reason"))
        rows = self.db.execute(
            "SELECT d.id, t.name, k.name, d.kind, d.status, d.n_keyframes, d.started, d.ended" + extra +
            " FROM demonstrations d JOIN teachers t ON d.teacher_id = t.id"
            " JOIN skills k ON d.skill_id = k.id ORDER BY d.id").fetchall()
        return [{"id": r[0], "teacher": r[1], "skill": r[2], "kind": r[3], "status": r[4],
                 "complete": r[4] == "complete", "n_keyframes": r[5], "started": r[6], "ended": r[7],
                 "outcome": self._outcome(r[0], r[8]), "reason": r[9]}
                for r in rows]

    def _outcome(self, demo_id: int, text: str | None) -> dict[str, Any] | None:
        if text is None:
            return None
        try:
            return dict(json.loads(text))
        except (ValueError, TypeError) as err:
            raise FormatError(f"{self.path}: demonstration {demo_id}: outcome is not a JSON object "
                              f"({err})") from None

    def count_demos(self, teacher: str | None = None, skill: str | None = None) -> int:
        return sum(1 for d in self.list_demos() if d["complete"] and teacher in (None, d["teacher"])
                   and skill in (None, d["skill"]))

    @_reads
    def keyframe_data(self, demo_id: int) -> list[dict[str, Any]]:
        """Raw data of a demonstration's keyframes: per keyframe ``command``, ``time`` and the arrays."""
        rows = self.db.execute("SELECT idx, command, time, data FROM keyframes WHERE demo_id = ? "
                               "ORDER BY idx", (demo_id,)).fetchall()
        return [{"command": c, "time": t,
                 **unpack_keyframe(b, f"{self.path}: demonstration {demo_id} keyframe {i}")}
                for i, c, t, b in rows]

    @_reads
    def events(self, session_id: int | None = None) -> list[dict[str, Any]]:
        q = "SELECT session_id, time, state_from, state_to, command, ok, message FROM events"
        where = " WHERE session_id = ?" if session_id is not None else ""
        rows = self.db.execute(q + where + " ORDER BY id",
                               (() if session_id is None else (session_id,))).fetchall()
        keys = ("session_id", "time", "state_from", "state_to", "command", "ok", "message")
        return [dict(zip(keys, r)) for r in rows]

    @_reads
    def to_demoset(self, teacher: str | None = None, skill: str | None = None) -> Any:
        """The complete demonstrations (optionally of one teacher / skill) as a :class:`keylfd.data.DemoSet`.

        Raises DataError when there is none.
        """
        from keylfd.data.demonstration import Demonstration, DemoSet, Keyframe

        demos = []
        for d in self.list_demos():
            if not d["complete"] or teacher not in (None, d["teacher"]) or skill not in (None, d["skill"]):
                continue
            pose = self.db.execute("SELECT object_pose FROM demonstrations WHERE id = ?",
                                   (d["id"],)).fetchone()[0]
            kfs, data = [], self.keyframe_data(d["id"])
            for i, k in enumerate(data):
                action = k.get("action") if d["kind"] == "kinesthetic" else None
                if d["kind"] == "kinesthetic" and action is None:
                    raise FormatError(f"{self.path}: demonstration {d['id']} keyframe {i}: action missing")
                kfs.append(Keyframe(action, k["goal"]))
            demos.append(Demonstration(tuple(kfs), kind=d["kind"], teacher=d["teacher"], skill=d["skill"],
                                       object_pose=None if pose is None else np.array(json.loads(pose)),
                                       meta={"store_id": d["id"], "commands": [k["command"] for k in data],
                                             "outcome": d["outcome"]}))
        if not demos:
            raise DataError(f"{self.path}: no complete demonstration for teacher={teacher!r}, "
                            f"skill={skill!r}")
        return DemoSet(demos)


class _Tx:
    """``with`` block running its statements in one IMMEDIATE transaction (rolled back on error)."""

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self) -> None:
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self.db.execute("COMMIT" if exc_type is None else "ROLLBACK")

