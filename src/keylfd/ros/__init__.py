"""ROS recordings in and out, with the pure-Python ``rosbags`` library (extra ``ros``; no ROS installation).

* :mod:`.bag` opens ROS 1 ``.bag`` files and ROS 2 bags (sqlite3 ``.db3`` or ``.mcap`` storage) and
  reads topics into time-indexed streams;
* :mod:`.messages` decodes the message types keylfd reads (images, depth, camera info, poses, TF,
  point clouds);
* :mod:`.robot` and :mod:`.camera` are bag-backed implementations of :mod:`keylfd.robot`'s
  ``Robot`` and ``Camera`` protocols;
* :mod:`.importer` drives :class:`keylfd.teach.session.Session` with them, exactly as a live
  teaching session is driven, into a session store (``keylfd import``);
* :mod:`.exporter` writes a session back as a ROS 2 mcap bag (``keylfd sessions export --format bag``).
"""

from __future__ import annotations

import importlib

from keylfd.errors import FormatError

EXTRA = "reading and writing ROS bags needs the 'ros' extra (pip install 'keylfd[ros]')"


class BagError(FormatError):
    """A recording that cannot be imported: unreadable, a topic missing, a keyframe without data near it."""


def require_rosbags() -> None:
    """Raise :class:`BagError` with one line naming the extra when ``rosbags`` is not installed."""
    try:
        # imported, not only looked up: a broken install fails here too, with the same one line
        importlib.import_module("rosbags")
    except ImportError:
        raise BagError(EXTRA) from None
