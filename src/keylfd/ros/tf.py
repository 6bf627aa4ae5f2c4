"""Frame look-ups in a recording's ``/tf`` and ``/tf_static`` (no tf2 needed).

The transforms form a tree of frames; a look-up walks the path between two frames and
composes the edges, static ones as recorded and dynamic ones at the message nearest the
asked time (within a tolerance: a real arm moves, so an old transform is a wrong one).
"""

from __future__ import annotations

import functools
from collections import defaultdict, deque
from collections.abc import Callable, Iterable

import numpy as np

from keylfd.execution import poses
from keylfd.ros import BagError
from keylfd.ros.bag import Stream


class TfTree:
    """The frames of a recording.

    Parameters
    ----------
    static : iterable of (parent, child, stamp_ns, pose (7,))
        From ``/tf_static``: the child frame's pose in the parent frame.
    dynamic : iterable of (parent, child, stamp_ns, pose (7,))
        From ``/tf``.
    reach : int, optional
        When ``dynamic`` holds only the messages within ``reach`` ns of the times asked for later
        (see :class:`keylfd.ros.bag.Stream`).
    far : callable, optional
        ``far(parent, child, t) -> gap ns or None``: the whole recording's nearest transform of an
        edge, for the error message when the part read had none near.
    """

    def __init__(self, static: Iterable[tuple[str, str, int, np.ndarray]] = (),
                 dynamic: Iterable[tuple[str, str, int, np.ndarray]] = (), reach: int | None = None,
                 far: Callable[[str, str, int], int | None] | None = None):
        self.static: dict[tuple[str, str], np.ndarray] = {}
        for parent, child, _, pose in static:
            self.static[(parent, child)] = pose  # latched: the last one recorded holds
        series: dict[tuple[str, str], list[tuple[int, np.ndarray]]] = defaultdict(list)
        for parent, child, t, pose in dynamic:
            series[(parent, child)].append((t, pose))
        self.dynamic: dict[tuple[str, str], Stream] = {}
        for edge, rows in series.items():
            rows.sort(key=lambda r: r[0])
            self.dynamic[edge] = Stream("/tf", np.array([r[0] for r in rows], dtype=np.int64),
                                        tuple(r[1] for r in rows), reach,
                                        None if far is None else functools.partial(far, *edge))
        self.graph: dict[str, set[str]] = defaultdict(set)
        for parent, child in (*self.static, *self.dynamic):
            self.graph[parent].add(child)
            self.graph[child].add(parent)

    @property
    def frames(self) -> list[str]:
        return sorted(self.graph)

    def _path(self, target: str, source: str) -> list[str]:
        for frame in (target, source):
            if frame not in self.graph:
                raise BagError(f"frame {frame!r} is in no /tf or /tf_static transform; frames: "
                               f"{', '.join(self.frames) or 'none'}")
        prev: dict[str, str | None] = {target: None}
        todo = deque([target])
        while todo:
            f = todo.popleft()
            for g in self.graph[f]:
                if g not in prev:
                    prev[g] = f
                    todo.append(g)
        if source not in prev:
            raise BagError(f"frames {target!r} and {source!r} are not connected by /tf or /tf_static")
        path = [source]
        while path[-1] != target:
            path.append(prev[path[-1]])
        return path[::-1]

    def _edge(self, parent: str, child: str, t: int, tolerance: int) -> np.ndarray:
        if (parent, child) in self.static:
            return self.static[(parent, child)]
        stream = self.dynamic[(parent, child)]
        i, gap = stream.nearest(t)
        if gap > tolerance:
            raise BagError(f"transform {parent!r} -> {child!r}: "
                           f"no /tf message within {tolerance * 1e-9:.3f} s ({stream.gap_text(t, gap)})")
        return stream.values[i]

    def lookup(self, target: str, source: str, t: int, tolerance: int) -> np.ndarray:
        """Pose (7,) of frame ``source`` in frame ``target`` at time ``t`` (ns)."""
        path = self._path(target, source)
        pose = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        for n, (a, b) in enumerate(zip(path[:-1], path[1:])):
            if (a, b) in self.static or (a, b) in self.dynamic:
                step = self._edge(a, b, t, tolerance)
            else:
                step = poses.invert(self._edge(b, a, t, tolerance))
            pose = step if n == 0 else poses.compose(pose, step)  # one edge: the recorded numbers as they are
        return pose
