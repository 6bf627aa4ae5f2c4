"""What a session store holds: its SQLite schema and the encoding of one keyframe's arrays.

Keyframe data (goal vector, action pose, end-effector and box pose, box size, the raw
object points and colours) is one ``np.savez_compressed`` BLOB per keyframe, read back
with ``allow_pickle=False``.  See :mod:`keylfd.teach.store` for durability and versions.

Outcomes and reasons
--------------------
Two nullable columns of ``demonstrations`` were added within schema version 1:
``outcome`` (JSON: what happened physically, e.g. a simulated study's
``{"success": ..., "quantities": {...}}``, written after the demonstration by
whoever knows it) and ``reason`` (why a demonstration was abandoned or
retracted).  A store written before them opens as it always did; writing
an outcome or a reason adds the columns first (``ALTER TABLE ... ADD COLUMN``),
and reading reports None while they are missing.
"""

from __future__ import annotations

import io
import zipfile
import zlib
from typing import TYPE_CHECKING

import numpy as np

from keylfd.errors import FormatError

if TYPE_CHECKING:  # capture loads perception and the robot interfaces: reading a store needs neither
    from keylfd.teach.capture import CapturedKeyframe

SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE teachers (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE);
CREATE TABLE skills (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE);
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY, teacher_id INTEGER NOT NULL REFERENCES teachers(id),
    pid INTEGER NOT NULL, host TEXT NOT NULL, started REAL NOT NULL);
CREATE TABLE demonstrations (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id),
    teacher_id INTEGER NOT NULL REFERENCES teachers(id), skill_id INTEGER NOT NULL REFERENCES skills(id),
    kind TEXT NOT NULL CHECK (kind IN ('kinesthetic', 'goal_only')),
    status TEXT NOT NULL CHECK (status IN ('pending', 'complete', 'abandoned')),
    n_keyframes INTEGER NOT NULL DEFAULT 0, object_pose TEXT, started REAL NOT NULL, ended REAL,
    outcome TEXT, reason TEXT);
CREATE TABLE keyframes (
    demo_id INTEGER NOT NULL REFERENCES demonstrations(id), idx INTEGER NOT NULL,
    command TEXT NOT NULL, time REAL NOT NULL, data BLOB NOT NULL, PRIMARY KEY (demo_id, idx));
CREATE TABLE events (
    id INTEGER PRIMARY KEY, session_id INTEGER NOT NULL REFERENCES sessions(id), time REAL NOT NULL,
    state_from TEXT NOT NULL, state_to TEXT NOT NULL, command TEXT, ok INTEGER NOT NULL,
    message TEXT NOT NULL);
CREATE INDEX demonstrations_by_teacher_skill ON demonstrations (teacher_id, skill_id, status);
"""

TABLES = ("teachers", "skills", "sessions", "demonstrations", "keyframes", "events")
ARRAYS = ("goal", "action", "ee_pose", "box_pose", "box_size", "object_xyz", "object_rgb")


def pack_keyframe(kf: CapturedKeyframe) -> bytes:
    arrays = {k: getattr(kf, k) for k in ARRAYS if getattr(kf, k) is not None}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def unpack_keyframe(blob: bytes, where: str) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise FormatError(f"{where}: keyframe data is not a valid .npz ({err})") from None
