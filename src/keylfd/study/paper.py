"""The paper's numbers (Akgun & Thomaz, Sec. 6, Tables 2 and 3), transcribed for printing beside ours.

Accuracies and rates are in percent, as printed in the paper; participants are
numbered 1-8.  Table 2(a) pour, participant 1, "Reduced" reads 30.1 in the
paper (not a multiple of 1/42 — likely a typo for 30.9) and is kept as printed.
Table 3 gives TP : TN and FP : FN per participant (positive = judged success),
five executions each.
"""

from __future__ import annotations

import re

#: The paper's two evaluation skills; our skill names map onto them by :func:`paper_skill`.
SKILLS: tuple[str, ...] = ("close_box", "pour")
PARTICIPANTS: tuple[int, ...] = tuple(range(1, 9))

#: Sec. 6.1.1 (text): average recognition accuracy of the aggregate (leave-one-participant-out) models.
AGGREGATE: dict[str, dict[str, float]] = {
    "close_box": {"all": 100.0, "reduced": 100.0, "action": 89.6},
    "pour": {"all": 100.0, "reduced": 100.0, "action": 97.5},
}


def _cols(*values: float) -> dict[int, float]:
    return dict(zip(PARTICIPANTS, values))


#: Table 2(a), 1vs7: trained with one participant, tested against the other seven.
TABLE2A: dict[str, dict[str, dict[int, float]]] = {
    "close_box": {"all": _cols(0, 88.9, 58.7, 98.4, 88.9, 98.4, 96.8, 63.5),
                  "reduced": _cols(0, 71.4, 38.1, 95.2, 85.7, 92.9, 100.0, 42.9)},
    "pour": {"all": _cols(76.2, 60.3, 71.4, 95.2, 81.0, 85.7, 71.4, 60.3),
             "reduced": _cols(30.1, 45.2, 83.3, 47.6, 73.8, 71.4, 61.9, 71.4)},
}
TABLE2A_AVG: dict[str, dict[str, float]] = {"close_box": {"all": 74.2, "reduced": 65.8},
                                            "pour": {"all": 75.2, "reduced": 60.7}}

#: Table 2(b), single user: leave-one-out within each participant's 8-9 demonstrations.
TABLE2B: dict[str, dict[str, dict[int, float]]] = {
    "close_box": {"all": _cols(100.0, 88.9, 100.0, 88.9, 100.0, 77.8, 88.9, 100.0),
                  "reduced": _cols(100.0, 83.3, 100.0, 100.0, 100.0, 100.0, 100.0, 66.7)},
    "pour": {"all": _cols(88.9, 100.0, 100.0, 75.0, 100.0, 100.0, 88.9, 75.0),
             "reduced": _cols(66.7, 66.7, 100.0, 40.0, 100.0, 100.0, 100.0, 40.0)},
}
TABLE2B_AVG: dict[str, dict[str, float]] = {"close_box": {"all": 93.6, "reduced": 93.8},
                                            "pour": {"all": 91.0, "reduced": 76.7}}


def _t3(rate: float, tp: int, tn: int, fp: int, fn: int) -> dict[str, float]:
    return {"execution": rate, "tp": tp, "tn": tn, "fp": fp, "fn": fn}


#: Table 3: execution success (%) and monitoring outcomes of 5 executions per participant.
TABLE3: dict[str, dict[int, dict[str, float]]] = {
    "close_box": {1: _t3(100, 5, 0, 0, 0), 2: _t3(0, 0, 5, 0, 0), 3: _t3(60, 2, 2, 0, 1),
                  4: _t3(40, 2, 3, 0, 0), 5: _t3(40, 2, 1, 2, 0), 6: _t3(100, 5, 0, 0, 0),
                  7: _t3(40, 2, 2, 1, 0), 8: _t3(80, 4, 1, 0, 0)},
    "pour": {1: _t3(100, 5, 0, 0, 0), 2: _t3(100, 5, 0, 0, 0), 3: _t3(0, 0, 3, 2, 0),
             4: _t3(100, 4, 0, 0, 1), 5: _t3(100, 5, 0, 0, 0), 6: _t3(100, 5, 0, 0, 0),
             7: _t3(0, 0, 4, 1, 0), 8: _t3(100, 5, 0, 0, 0)},
}
#: Sec. 6.2-6.3 (text): aggregate execution success and monitoring accuracy (%).
TABLE3_OVERALL: dict[str, dict[str, float]] = {"close_box": {"execution": 57.5, "monitoring": 90.0},
                                               "pour": {"execution": 75.0, "monitoring": 90.0}}

_ALIASES = {"close_box": "close_box", "closebox": "close_box", "close_the_box": "close_box",
            "box": "close_box", "close": "close_box", "pour": "pour", "pouring": "pour"}


def paper_skill(name: str) -> str | None:
    """The paper skill our skill ``name`` corresponds to ("close_box", "pour") or None."""
    key = re.sub(r"[^a-z]+", "_", name.lower()).strip("_")
    return _ALIASES.get(key, _ALIASES.get(key.replace("_", "")))


def paper_participants(teachers: list[str]) -> dict[str, int | None]:
    """The paper participant printed beside each of our ``teachers``.

    When every name ends in a distinct number 1-8 ("p3", "teacher-3") those
    numbers are used; otherwise the teachers' order (sorted) gives 1, 2, ...
    The pairing is for layout only: our simulated teachers are not the paper's
    participants, and only averages are comparable.
    """
    ordered = sorted(teachers)
    numbers = [re.search(r"(\d+)$", t) for t in ordered]
    values = [int(m.group(1)) if m else None for m in numbers]
    if all(v in PARTICIPANTS for v in values) and len(set(values)) == len(values):
        return dict(zip(ordered, values))
    return {t: (k + 1 if k + 1 in PARTICIPANTS else None) for k, t in enumerate(ordered)}
