"""The study's per-phase profile: wall time, the work its tasks did, and the HMM fits it ran.

A phase is a named block of :func:`run_study <keylfd.study.run.run_study>` (collection,
cross-validation, calibration, trials, benchmark, each beyond-the-paper experiment).  For each
it records the wall seconds of the block and the difference of this process's fit tally
(:mod:`keylfd.tally`) across it, which includes the fits of every worker task
(:func:`keylfd.study.parallel.map_tasks` merges them) and the tasks' own wall and CPU seconds
summed over workers (``task_wall``, ``task_cpu``: the phase's work whatever the machine's load).
``already_done`` counts the calls whose exact computation (same sequences, settings and seed)
an earlier phase had made.  Everything here goes to ``timings.json``, never to results.json.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from keylfd import tally


@dataclass(frozen=True)
class Profile:
    """Phases in the order they ran: name -> ``{"seconds": wall, "fits": tally summary}``."""

    phases: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: The process's tally when the run began (what ran before, e.g. another study in a test, is not counted).
    start: tally.Tally = field(default_factory=lambda: tally.current().copy())

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Time the block and count the fits it ran under ``name`` (a name seen again adds a suffix)."""
        before = tally.current().copy()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            seconds = time.perf_counter() - t0
            done = tally.current().since(before)
            key = name
            while key in self.phases:
                key += "+"
            self.phases[key] = {"seconds": round(seconds, 3),
                                "fits": done.summary(earlier=before.since(self.start))}

    def seconds(self, name: str) -> float:
        """Wall seconds of phase ``name``."""
        return float(self.phases[name]["seconds"])

    def as_dict(self) -> dict[str, Any]:
        """The phases and, over the whole run, the fits counted (``total``)."""
        return {"phases": self.phases, "total": tally.current().since(self.start).summary()}


def table(profile: dict[str, Any]) -> list[tuple[str, float, float, int, int, int, float]]:
    """Rows (phase, wall s, task CPU s, select_bic calls, of them repeats, Baum-Welch fits, ridge s)
    of a profile's :meth:`Profile.as_dict`; a repeat is a selection made before in the phase or run
    (``redundant``)."""
    rows = []
    for name, p in profile["phases"].items():
        fits = p["fits"]
        sel = fits.get("select_bic", {})
        repeats = int(sel.get("redundant", 0))
        rows.append((name, float(p["seconds"]), float(fits.get("task_cpu", {}).get("seconds", 0.0)),
                     int(sel.get("calls", 0)), repeats, int(fits.get("baum_welch", {}).get("calls", 0)),
                     float(fits.get("choose_ridge", {}).get("seconds", 0.0))))
    return rows


def markdown(profile: dict[str, Any]) -> str:
    """The profile as a markdown section (appended to report.md; wall clock, so not in results.json)."""
    lines = ["## Run profile", "",
             "Wall seconds of each phase of this run, the CPU seconds its tasks used (summed over workers), "
             "the HMM selections it ran, how many of them repeated a computation already made in the run "
             "(same sequences, settings and seed), its single Baum-Welch fits and the seconds inside "
             "ridge searches (summed over workers). From `timings.json`, which also has every count.", "",
             "| phase | wall s | task CPU s | select_bic | repeats | Baum-Welch fits | ridge search s |",
             "|---|---|---|---|---|---|---|"]
    for name, wall, cpu, sel, rep, bw, ridge in table(profile):
        lines.append(f"| {name} | {wall:.1f} | {cpu:.1f} | {sel} | {rep} | {bw} | {ridge:.1f} |")
    return "\n".join(lines) + "\n"
