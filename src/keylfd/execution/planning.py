"""State-path planners of the action model.

The paper's Algorithm 1 and planners that keep the demonstrated structure.

Alg. 1 (:func:`keylfd.execution.action.state_path`) takes the most likely *path* from a
prior to a terminal state; the shortest chain of likely transitions wins, so a
state that the demonstrations visit between two visits of another one (above
the bowl -> tilted over it -> above) is cut out.  The planners here keep it:

``"viterbi"``
    The most probable state sequence of the demonstrations' typical length L
    (the median number of kinesthetic keyframes) under pi, T and zeta with no
    observations: argmax over s_1..s_L of log pi_s1 + sum log T + log zeta_sL,
    the Viterbi recursion with zero emission scores
    (:func:`keylfd.hmm._em.viterbi`).  Revisits are allowed (the demonstrations
    make them), self-transitions are not: the same pose twice is no motion, and
    with them the recursion spends the length in a state of large
    self-probability (measured: one-keyframe pour plans).  When no sequence of
    L keyframes has a positive probability, the longest shorter one is taken.
``"coverage"``
    The most probable path (log pi + sum log T + log zeta, no self-transitions)
    that visits every state that most demonstrations visit (more than half of
    the kinesthetic demonstrations' Viterbi paths, :data:`COMMON`): Dijkstra on
    the graph of (state, set of required states visited so far) with edge
    weights -log T.  Without required states it is Alg. 1 with revisits allowed.

``"medoid"``
    ``coverage``'s path through each state's medoid keyframe: a keyframe a teacher
    showed instead of the states' mean (:mod:`keylfd.execution.keyframes`, rule
    ``"medoids"``).
``"split"``
    ``coverage``'s path; a state whose keyframes form two clusters (the cup half-way
    and fully tipped) is gone through as both clusters' medoids in the order the
    demonstrations showed them, every other state as its medoid (rule ``"clusters"``).
``"demo"``
    ``split``'s keyframes along a *demonstrated* state path: of the demonstrations'
    Viterbi paths (consecutive repeats merged) that visit every common state, the
    most probable under pi, T and zeta (:func:`demonstrated_path`); ``coverage``'s
    path when none does.  Where the teachers' tilt is split between two states
    that each half of the demonstrations visit, neither is common and ``coverage``
    leaves both out (measured at seeds 0 and 1); a demonstrated path keeps one.
``"demo_means"``
    ``demo``'s path through the emission means, except where a state's keyframes form two
    clusters (rule ``"split_means"``): ``demo``'s gain on pour without the medoids that
    push close_box's box (README, "Planners").

All need what the demonstrations did -- their lengths, their Viterbi paths
under the action model and their keyframes -- which :func:`action_structure`
computes and :class:`keylfd.skill.Skill` stores in ``info``.  A skill saved before
that was stored plans with L = N (the number of states), no required states and
the emission means.

*Retry.*  :func:`retry_plans` yields different plans of one skill, best first:
the state path of the skill's planner (:mod:`keylfd.execution.planning`, the library's
default unless told), then the other planners' paths where they differ and
keep every state most demonstrations visit, then trajectories whose keyframes
are drawn from the states' emission Gaussians along the first path.  A path
that leaves out a demonstrated step (Alg. 1's shortest chains often do) is
not worth a try of its own: resampling the keyframes of a complete path
varies what most often goes wrong (how far, how low, how much tilt).
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.execution import action
from keylfd.execution.keyframes import path_keyframe_visits
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.hmm._em import viterbi
from keylfd.ranges import check_int
from keylfd.execution.trajectory import Trajectory

__all__ = ["COMMON", "DEFAULT_PLANNER", "KEYFRAMES", "PLANNERS", "action_structure", "common_states",
           "coverage_path", "demonstrated_path", "Plan", "plan_keyframes", "plan_path", "plan_trajectory",
           "retry_plans", "sampled_keyframes", "typical_length", "viterbi_path"]

#: Planner names: the paper's Alg. 1 and the six of this module.
PLANNERS: tuple[str, ...] = ("alg1", "viterbi", "coverage", "medoid", "split", "demo", "demo_means")
#: Where each planner's keyframes come from (a rule of :data:`keylfd.execution.keyframes.KEYFRAME_RULES`).
KEYFRAMES: dict[str, str] = {"alg1": "means", "viterbi": "means", "coverage": "means", "medoid": "medoids",
                             "split": "clusters", "demo": "clusters",
                             "demo_means": "split_means"}
#: The planner :meth:`keylfd.skill.Skill.plan` uses unless told (chosen by measurement, see the README).
DEFAULT_PLANNER = "demo_means"
#: A state is "common" when more than this fraction of the demonstrations visit it.
COMMON = 0.5
#: Most required states :func:`coverage_path` accepts (its graph has N * 2**k nodes).
MAX_REQUIRED = 12


def check_planner(name: str) -> str:
    if name not in PLANNERS:
        raise InvalidChoiceError("planner", name, PLANNERS)
    return name


def action_structure(model: Any, sequences: Sequence[np.ndarray]) -> dict[str, list]:
    """What the demonstrations did under the fitted action model (JSON-serialisable, for ``Skill.info``).

    ``sequences``: the prepared kinesthetic keyframes, shape (T_k, 7) each (object frame).  Returns
    ``{"action_lengths": [T_k], "action_paths": [[Viterbi states]], "action_keyframes": [[[7 floats]]]}``.
    """
    return {"action_lengths": [int(len(s)) for s in sequences],
            "action_paths": [[int(v) for v in model.predict(np.asarray(s))] for s in sequences],
            "action_keyframes": [np.asarray(s, dtype=np.float64).tolist() for s in sequences]}


def typical_length(info: Mapping[str, Any], n_states: int) -> int:
    """The median demonstration length (rounded up), or ``n_states`` when ``info`` has no lengths."""
    lengths = info.get("action_lengths") or []
    return max(1, int(np.ceil(np.median(lengths)))) if lengths else int(n_states)


def common_states(info: Mapping[str, Any], n_states: int, fraction: float = COMMON) -> tuple[int, ...]:
    """States visited by more than ``fraction`` of the demonstrations' Viterbi paths (none without paths)."""
    paths = info.get("action_paths") or []
    if not paths:
        return ()
    counts = np.zeros(n_states)
    for p in paths:
        counts[sorted({int(s) for s in p if 0 <= int(s) < n_states})] += 1
    return tuple(int(s) for s in np.flatnonzero(counts > fraction * len(paths)))


def _start_mask(log_pi: np.ndarray, start_state: int | None) -> np.ndarray:
    if start_state is None:
        return log_pi
    if not 0 <= start_state < log_pi.size:
        raise DataError(f"start_state: expected a state in 0..{log_pi.size - 1}, got {start_state}")
    out = np.full_like(log_pi, -np.inf)
    out[start_state] = log_pi[start_state]
    return out


def viterbi_path(model: Any, length: int, start_state: int | None = None) -> action.StatePath:
    """The most probable sequence of ``length`` states, no state twice in a row, under pi, T, zeta.

    No observations enter.

    ``log_prob`` is log pi + sum log T + log zeta of the returned sequence.  If no sequence of
    ``length`` states has a positive probability, the longest shorter one that has (at least two
    states in a model of two or more).  ``start_state`` fixes the first state.
    """
    check_int(length, "length", 1)
    log_pi, log_t, log_zeta = action._parameters(model)
    log_pi = _start_mask(log_pi, start_state)
    n = log_pi.size
    log_t = log_t.copy()
    np.fill_diagonal(log_t, -np.inf)
    for k in range(int(length) if n > 1 else 1, 1 if n > 1 else 0, -1):
        states, score = viterbi(np.zeros((k, n)), log_pi, log_t, log_zeta)
        if np.isfinite(score):
            return action.StatePath(tuple(int(v) for v in states), score)
    raise DataError(f"viterbi planner: no state sequence of 2..{length} keyframes has a positive probability")


def coverage_path(model: Any, required: Sequence[int], start_state: int | None = None) -> action.StatePath:
    """The most probable prior-to-terminal path (no self-transitions) through every ``required`` state.

    Dijkstra over (state, visited subset of ``required``); the path score is
    log pi + sum log T + log zeta.  ``start_state`` fixes the first state.  In a model
    with two or more states the path has at least two keyframes (as Alg. 1's).
    """
    log_pi, log_t, log_zeta = action._parameters(model)
    log_pi = _start_mask(log_pi, start_state)
    n = log_pi.size
    req = sorted({int(r) for r in required})
    if any(not 0 <= r < n for r in req):
        raise DataError(f"required: states must be in 0..{n - 1}, got {req}")
    if len(req) > MAX_REQUIRED:
        raise DataError(f"required: at most {MAX_REQUIRED} states, got {len(req)}")
    bit = {s: 1 << i for i, s in enumerate(req)}
    full = (1 << len(req)) - 1
    # Costs are -log probabilities >= 0, so Dijkstra is exact; the terminal term is an edge to a sink.
    # A node is (state, visited mask, moved): "moved" = the path has left its first state.
    dist: dict[tuple[int, int, int], float] = {}
    prev: dict[tuple[int, int, int], tuple[int, int, int] | None] = {}
    heap: list[tuple[float, int, int, int]] = []
    moved_needed = 1 if n > 1 else 0
    for first in np.flatnonzero(np.isfinite(log_pi)):
        node = (int(first), bit.get(int(first), 0), 0)
        cost = -float(log_pi[first])
        if cost < dist.get(node, np.inf):
            dist[node], prev[node] = cost, None
            heapq.heappush(heap, (cost, *node))
    best, best_node = np.inf, None
    done: set[tuple[int, int, int]] = set()
    while heap:
        cost, s, mask, moved = heapq.heappop(heap)
        here = (s, mask, moved)
        if here in done or cost > dist[here]:
            continue
        done.add(here)
        if cost >= best:
            break
        if mask == full and moved >= moved_needed and np.isfinite(log_zeta[s]) and cost - log_zeta[s] < best:
            best, best_node = cost - float(log_zeta[s]), here
        for t in np.flatnonzero(np.isfinite(log_t[s])):
            if t == s:
                continue
            nxt = (int(t), mask | bit.get(int(t), 0), 1)
            c = cost - float(log_t[s, t])
            if c < dist.get(nxt, np.inf):
                dist[nxt], prev[nxt] = c, here
                heapq.heappush(heap, (c, *nxt))
    if best_node is None:
        raise DataError(f"coverage planner: no path from a prior to a terminal state visits the states {req}")
    states = []
    back: tuple[int, int, int] | None = best_node
    while back is not None:
        states.append(back[0])
        back = prev[back]
    return action.StatePath(tuple(reversed(states)), -best)


def plan_path(model: Any, info: Mapping[str, Any], planner: str = DEFAULT_PLANNER,
              start_state: int | None = None) -> action.StatePath:
    """The state path of ``planner`` (one of :data:`PLANNERS`) for an action model.

    ``info`` is the skill's info dictionary (demonstrated lengths and paths).
    """
    check_planner(planner)
    n = int(np.asarray(model.startprob_).size)
    if planner == "alg1":
        paths = action.state_paths(model, start_state)
        if not paths:
            raise DataError("state_path: no prior state connects to a terminal state in the action model")
        return paths[0]
    if planner == "viterbi":
        return viterbi_path(model, typical_length(info, n), start_state)
    if planner in ("demo", "demo_means"):
        found = demonstrated_path(model, info, start_state)
        if found is not None:
            return found
    return coverage_path(model, common_states(info, n), start_state)


def demonstrated_path(model: Any, info: Mapping[str, Any], start_state: int | None = None,
                      fraction: float = COMMON) -> action.StatePath | None:
    """The most probable of the demonstrations' own state paths that visit every common state.

    The Viterbi paths in ``info["action_paths"]`` with consecutive repeats merged (a state the
    teacher marked twice is one state of the plan), scored by log pi + sum log T + log zeta; in a
    model of two or more states only paths of two or more states count, and with ``start_state``
    only those starting there.  None when no demonstrated path qualifies (or ``info`` has none).
    """
    log_pi, log_t, log_zeta = action._parameters(model)
    n = log_pi.size
    common = set(common_states(info, n, fraction))
    best: action.StatePath | None = None
    for raw in info.get("action_paths") or []:
        states = tuple(int(s) for k, s in enumerate(raw) if k == 0 or int(s) != int(raw[k - 1]))
        if (not states or (n > 1 and len(states) < 2) or not common <= set(states)
                or (start_state is not None and states[0] != start_state) or max(states) >= n):
            continue
        score = float(log_pi[states[0]] + sum(log_t[a, b] for a, b in zip(states, states[1:]))
                      + log_zeta[states[-1]])
        if np.isfinite(score) and (best is None or score > best.log_prob):
            best = action.StatePath(states, score)
    return best


def plan_keyframes(model: Any, info: Mapping[str, Any], path: action.StatePath | Sequence[int],
                   planner: str = DEFAULT_PLANNER) -> np.ndarray:
    """The keyframes ``planner`` executes along ``path``: shape (K, 7), object frame, K >= len(path).

    The emission means for ``alg1``, ``viterbi`` and ``coverage`` (Alg. 1's line 13), demonstrated
    keyframes for ``medoid``, ``split`` and ``demo``, the means except at split states for
    ``demo_means`` (:data:`KEYFRAMES`).
    """
    return _planned_visits(model, info, path, planner)[0]


def _planned_visits(model: Any, info: Mapping[str, Any], path: action.StatePath | Sequence[int],
                    planner: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`plan_keyframes` (K, 7) and the position in ``path`` each keyframe plans (K,)."""
    check_planner(planner)
    states = list(path.states if isinstance(path, action.StatePath) else path)
    if KEYFRAMES[planner] == "means":
        action._checked_states(model, states)
        return np.asarray(model.means_, dtype=np.float64)[states], np.arange(len(states))
    return path_keyframe_visits(model, info, states, KEYFRAMES[planner])


def sampled_keyframes(model: Any, info: Mapping[str, Any], path: action.StatePath | Sequence[int],
                      planner: str = DEFAULT_PLANNER, random_state: int | np.random.Generator | None = None,
                      scale: float = 1.0) -> np.ndarray:
    """:func:`plan_keyframes` moved by draws from the states' emission Gaussians: (K, 7), object frame.

    One draw per position of ``path`` (``model.sample`` along it, "the variance on the action
    model"); each keyframe planned for that position moves by the draw's deviation from the state's
    mean times ``scale``, so that a split state's two demonstrated keyframes stay two.  With the
    means (``alg1``, ``coverage``, ...) and ``scale`` 1 the keyframes are the draws.  Quaternions
    are projected onto unit length with consistent signs (:func:`keylfd.execution.action.keyframe_poses`).
    """
    rows, visits = _planned_visits(model, info, path, planner)
    states = list(path.states if isinstance(path, action.StatePath) else path)
    means = np.asarray(model.means_, dtype=np.float64)[states]
    drawn, _ = model.sample(random_state=random_state, path=np.asarray(states, dtype=np.intp))
    return action.keyframe_poses(rows + float(scale) * (np.asarray(drawn) - means)[visits])


def plan_trajectory(model: Any, info: Mapping[str, Any], path: action.StatePath | Sequence[int],
                    planner: str = DEFAULT_PLANNER, object_pose: np.ndarray | None = None, v_avg: float = 0.1,
                    dt: float = 0.01, angular_speed: float = 0.5) -> Trajectory:
    """The spline through :func:`plan_keyframes`; robot frame with ``object_pose`` (7,), else object frame."""
    return action.trajectory_through(plan_keyframes(model, info, path, planner), object_pose, v_avg, dt,
                                     angular_speed)


@dataclass(frozen=True)
class Plan:
    """One plan of a skill: how it was made, its state path and its trajectory.

    Attributes
    ----------
    kind : {"most_likely", "next_best", "sampled"}
    path : StatePath
    trajectory : Trajectory
    keyframes : array, shape (K, 7)
        The plan's keyframes in the object frame: x, y, z, qw, qx, qy, qz.
    """

    kind: str
    path: action.StatePath
    trajectory: Trajectory
    keyframes: np.ndarray


def retry_plans(skill: Any, object_pose: np.ndarray | None = None, tries: int = 3,
                random_state: int | np.random.Generator | None = None, v_avg: float = 0.1, dt: float = 0.01,
                angular_speed: float = 0.5, planner: str = DEFAULT_PLANNER) -> Iterator[Plan]:
    """Up to ``tries`` different plans of ``skill`` (a :class:`keylfd.skill.Skill`), best first.

    ``planner``'s state path (kind ``"most_likely"``); then the other planners' paths
    (``"next_best"``) that differ from those and skip no state most demonstrations
    visit (:func:`keylfd.common_states`); then keyframes sampled from the
    emission Gaussians along the first path (``"sampled"``, ``random_state`` seeds them).
    ``object_pose`` (shape (7,), robot frame) puts the trajectories in the robot frame.
    """
    check_int(tries, "tries", 1)
    check_planner(planner)
    model = skill.action_model
    info = getattr(skill, "info", {}) or {}
    best = plan_path(model, info, planner)
    common = set(common_states(info, model.n_states))
    candidates = [best]
    for other in PLANNERS:
        if other != planner:
            try:
                path = plan_path(model, info, other)
            except DataError:
                continue
            if common <= set(path.states):
                candidates.append(path)
    kw = dict(v_avg=v_avg, dt=dt, angular_speed=angular_speed)
    rng = np.random.default_rng(random_state)
    means = np.asarray(model.means_, dtype=np.float64)
    seen: set[tuple[int, ...]] = set()
    made = 0
    for i, path in enumerate(candidates):
        if made == tries:
            return
        if path.states in seen:
            continue
        seen.add(path.states)
        points = plan_keyframes(model, info, path, planner) if i == 0 else means[list(path.states)]
        traj = action.trajectory_through(points, object_pose, **kw)
        made += 1
        yield Plan("most_likely" if i == 0 else "next_best", path, traj, action.keyframe_poses(points))
    while made < tries:
        drawn = sampled_keyframes(model, info, best, planner, rng)
        traj = action.trajectory_through(drawn, object_pose, **kw)
        made += 1
        yield Plan("sampled", best, traj, drawn)
