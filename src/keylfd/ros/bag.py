"""Open a recording and read its topics into time-indexed streams.

A recording is one or more ROS 1 ``.bag`` files, or one ROS 2 bag (a directory with
``metadata.yaml`` and sqlite3 ``.db3`` or ``.mcap`` storage; the storage file itself may be
named too).  Every message gets one time in integer nanoseconds: its ``header.stamp`` when it
has a non-zero one (the time the sensor took it), else the time the recorder logged it
(``stamps="bag"`` uses the log time throughout, for recordings whose header stamps run on
another clock).

Large topics (images) are never held whole: :meth:`Bag.nearest` keeps, in one pass, only
the message nearest each of a few query times.  Each method reads all the topics it is given
in one pass over the file (an image bag is mostly images: every pass reads them).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from keylfd.errors import InvalidChoiceError
from keylfd.ros import BagError, require_rosbags

STAMPS = ("header", "bag")

#: How much later than its header stamp a message may have been logged (ns): a time window over
#: header stamps is read as this much wider a window over the recorder's log times.
STAMP_SLACK = 1_000_000_000

#: ``decode(msg, msgtype, time_ns) -> value`` (see :mod:`keylfd.ros.messages`).
Decode = Callable[[Any, str, int], Any]


def _why(err: Exception) -> str:
    """A parser's error as one line (some span several, e.g. YAML's)."""
    return f"{type(err).__name__}: {' '.join(str(err).split())}"


def _stamp_ns(msg: Any, logged: int, stamps: str) -> int:
    header = getattr(msg, "header", None)
    if stamps == "header" and header is not None:
        ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
        if ns > 0:
            return ns
    return int(logged)


@dataclass(frozen=True, eq=False)
class Stream:
    """The decoded messages of one topic, in time order.

    Attributes
    ----------
    topic : str
    times : array of int64, shape (N,)
        Nanoseconds, non-decreasing.
    values : tuple, length N
        The decoded messages.
    reach : int or None
        When only the messages within ``reach`` ns of some query times were read, that
        distance; None when the whole topic was read.
    far : callable, optional
        ``far(t) -> gap ns or None`` looks through the whole topic for the message nearest
        ``t`` (for an error message, when the part read had none within ``reach``).
    """

    topic: str
    times: np.ndarray
    values: tuple
    reach: int | None = None
    far: Callable[[int], int | None] | None = None

    def __len__(self) -> int:
        return len(self.values)

    def nearest(self, t: int) -> tuple[int, int]:
        """Index of the message nearest ``t`` (ns) and its distance in ns (-1, 2**62 when empty)."""
        if not self.values:
            return -1, 2**62
        i = int(np.searchsorted(self.times, t))
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.times)),
                   key=lambda j: abs(int(self.times[j]) - t))
        return best, abs(int(self.times[best]) - t)

    def gap_text(self, t: int, gap: int) -> str:
        """How far from ``t`` the nearest message is (``gap`` as :meth:`nearest` found it)."""
        if self.reach is not None and gap > self.reach and self.far is not None:
            found = self.far(t)  # the part read had none near: the whole topic tells
            if found is None:
                return "the topic has no message at all"
            gap = found
        return f"nearest {gap * 1e-9:.3f} s away"


def _paths(paths: Sequence[str | Path]) -> list[Path]:
    out = []
    for p in map(Path, paths):
        if not p.exists():
            raise BagError(f"{p}: no such file or directory")
        if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
            p = p.parent  # a ROS 2 storage file: its bag is the directory
        if p.is_file() and p.suffix != ".bag":
            raise BagError(f"{p}: expected a ROS 1 .bag file or a ROS 2 bag directory (with metadata.yaml)")
        if p.is_dir() and not (p / "metadata.yaml").is_file():
            raise BagError(f"{p}: a directory without metadata.yaml is no ROS 2 bag")
        out.append(p)
    if not out:
        raise BagError("no recording given")
    if len({p.suffix == ".bag" for p in out}) > 1:
        raise BagError("cannot mix ROS 1 .bag files and ROS 2 bags in one import")
    return out


class Bag:
    """An open recording (use as a context manager).

    Parameters
    ----------
    paths : sequence of path
    stamps : {"header", "bag"}
        Which time a message has (see the module docstring).

    Raises
    ------
    BagError
        A path that does not exist, a truncated or foreign file, a bag without type definitions.
    """

    def __init__(self, paths: Sequence[str | Path], stamps: str = "header"):
        require_rosbags()
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        if stamps not in STAMPS:
            raise InvalidChoiceError("stamps", stamps, STAMPS)
        self.paths, self.stamps = _paths(paths), stamps
        self.name = ", ".join(map(str, self.paths))
        try:
            # Old ROS 2 bags carry no type definitions: read those with the Humble types.
            self.reader = AnyReader(self.paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self.reader.open()
        except Exception as err:  # the parsers raise many kinds on a truncated or foreign file
            raise BagError(f"{self.name}: not a readable ROS bag ({_why(err)})") from None
        self.topics: dict[str, str] = {name: info.msgtype or "" for name, info in self.reader.topics.items()}
        self.start_ns = int(self.reader.start_time) if self.topics else 0

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.reader.stack is not None:
            self.reader.close()

    def has(self, topic: str) -> bool:
        return topic in self.topics

    def require(self, topic: str, msgtypes: Sequence[str], what: str) -> str:
        """The message type of ``topic``; BagError when it is missing or of another type."""
        if topic not in self.topics:
            listed = ", ".join(f"{t} ({m})" for t, m in sorted(self.topics.items())) or "none"
            raise BagError(f"{self.name}: no topic {topic!r} ({what}); the recording has: {listed}")
        msgtype = self.topics[topic]
        if msgtype not in msgtypes:
            raise BagError(f"{self.name}: topic {topic!r} ({what}) is {msgtype!r}, expected "
                           + " or ".join(repr(m) for m in msgtypes))
        return msgtype

    def _messages(self, topics: Sequence[str],
                  ranges: Sequence[tuple[int | None, int | None]] = ((None, None),)):
        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:
            return  # (rosbags reads every topic when given no connection)
        try:
            for start, stop in ranges:
                for conn, logged, raw in self.reader.messages(connections=conns, start=start, stop=stop):
                    yield conn, logged, self.reader.deserialize(raw, conn.msgtype)
        except Exception as err:  # truncated chunk, bad CDR, ... in the middle of the file
            raise BagError(f"{self.name}: cannot read topic {', '.join(topics)} ({_why(err)})") \
                from None

    def _decode(self, topic: str, decode: Decode, msg: Any, msgtype: str, t: int) -> Any:
        try:
            return decode(msg, msgtype, t)
        except BagError as err:
            at = (t - self.start_ns) * 1e-9
            raise BagError(f"{self.name}: topic {topic!r}, message at {at:.3f} s: {err}") from None

    @staticmethod
    def _ranges(times: Sequence[int] | None, reach: int | None) -> list[tuple[int | None, int | None]]:
        """Log-time ranges within ``reach`` + STAMP_SLACK of the times, merged; everything without."""
        if times is None or reach is None:
            return [(None, None)]
        half = reach + STAMP_SLACK
        out: list[list[int]] = []
        for t in sorted(int(t) for t in times):
            if out and t - half <= out[-1][1]:
                out[-1][1] = t + half + 1
            else:
                out.append([t - half, t + half + 1])
        return [(a, b) for a, b in out]

    def streams(self, topics: dict[str, Decode], times: Sequence[int] | None = None,
                reach: int | None = None) -> dict[str, Stream]:
        """Every message of each topic as ``decode(msg, msgtype, time_ns)``, in time order; one pass.

        With ``times`` and ``reach`` (ns): only the messages within ``reach`` of one of the times.
        """
        rows: dict[str, list] = {topic: [] for topic in topics}
        for i, (conn, logged, msg) in enumerate(self._messages(list(topics), self._ranges(times, reach))):
            t = _stamp_ns(msg, logged, self.stamps)
            value = self._decode(conn.topic, topics[conn.topic], msg, conn.msgtype, t)
            rows[conn.topic].append((t, i, value))
        out = {}
        for topic, r in rows.items():
            r.sort(key=lambda row: (row[0], row[1]))  # stable: equal stamps keep the recorded order
            out[topic] = Stream(topic, np.array([row[0] for row in r], dtype=np.int64),
                                tuple(row[2] for row in r), None if times is None else reach)
        return out

    def stream(self, topic: str, decode: Decode) -> Stream:
        return self.streams({topic: decode})[topic]

    def nearest_gap(self, topic: str, t: int) -> int | None:
        """Distance in ns from ``t`` to the nearest message of ``topic`` (a whole pass; None: no message)."""
        gaps = (abs(_stamp_ns(msg, logged, self.stamps) - t) for _, logged, msg in self._messages([topic]))
        return min(gaps, default=None)

    def nearest(self, topics: dict[str, Decode], times: Sequence[int],
                reach: int | None = None) -> dict[str, Stream]:
        """For each topic and query time (ns), the decoded message nearest that time; one pass.

        Each Stream holds only the chosen messages (each once); messages are decoded only when
        chosen.  With ``reach`` (ns) only the parts of the recording within ``reach`` of the times
        are read, so a long video costs a few seconds of it per keyframe, not all of it.
        """
        queries = np.asarray(sorted(set(int(t) for t in times)), dtype=np.int64)
        best_gap = {topic: np.full(len(queries), np.iinfo(np.int64).max, dtype=np.int64)
                    for topic in topics}
        best: dict[str, list[tuple[int, Any, str] | None]] = {topic: [None] * len(queries)
                                                              for topic in topics}
        for conn, logged, msg in self._messages(list(topics), self._ranges(times, reach)):
            t = _stamp_ns(msg, logged, self.stamps)
            gap = np.abs(queries - t)
            bg = best_gap[conn.topic]
            better = np.flatnonzero(gap < bg)
            if better.size:
                bg[better] = gap[better]
                for q in better:
                    best[conn.topic][q] = (t, msg, conn.msgtype)
        out = {}
        for topic, decode in topics.items():
            chosen = {}
            for b in best[topic]:
                if b is not None and b[0] not in chosen:
                    chosen[b[0]] = self._decode(topic, decode, b[1], b[2], b[0])
            order = sorted(chosen)
            out[topic] = Stream(topic, np.array(order, dtype=np.int64), tuple(chosen[t] for t in order),
                                reach, None if reach is None else functools.partial(self.nearest_gap, topic))
        return out
