"""The study report: results.json, CSV tables, figures, report.md and report.html.

``write_report(results, out_dir)`` writes, from a results dict built by
:func:`keylfd.study.results.assemble_results` (checked first):

- ``results.json``  every number (sorted keys, no NaN; ``null`` log-likelihood = -inf);
- ``aggregate.csv``, ``table2a.csv``, ``table2b.csv``, ``table3.csv``, ``executions.csv``;
- ``execution.png``, ``monitoring.png``, ``loglik.png``, ``running.png``,
  ``cross_validation.png``, ``benchmark.png`` (when the monitoring benchmark ran) and,
  when scene overlays are given, ``scene_<k>.png``;
- ``report.md`` and ``report.html``: the headline figures (``results["summary"]``,
  :mod:`keylfd.study.report.summary`), the tables beside the paper's, the figures
  and a short reading generated from the numbers;
- with ``results["beyond"]`` (``keylfd study --improve``) also its sections and
  ``early_stop.png``, ``retry.png``, ``improvement.png``
  (:mod:`keylfd.study.report.beyond`).

The same results dict gives the same bytes (no timestamps).
"""

from __future__ import annotations

import csv
import html
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from keylfd.study.report import plots as report_plots
from keylfd.study.report.benchmark import CAPTION as BENCHMARK_CAPTION
from keylfd.study.report.benchmark import FIGURE as BENCHMARK_FIGURE
from keylfd.study.report.benchmark import benchmark_lines, has_benchmark, plot_benchmark
from keylfd.study.results import SceneOverlay
from keylfd.study.report.tables import TextTable, all_tables, pct, print_tables
from keylfd.study.results import results_schema_check
from keylfd.study.report.summary import build_summary, summary_lines
from keylfd.study.crossval.thresholds import RULES

__all__ = ["SceneOverlay", "print_tables", "reading", "write_report"]

LOW_SUCCESS = 0.5  # execution success below this is called "low" in the reading


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def _cv_rows(results: Mapping[str, Any], analysis: str) -> list[list[object]]:
    rows = []
    for skill, entry in results["skills"].items():
        for variant, v in entry[analysis].items():
            for t, row in v["per_teacher"].items():
                cal = row.get("thresholds", {}).get("calibrated", "")
                rows.append([skill, variant, t, row["n_test"], row["paper"], row["calibrated"], cal])
            rows.append([skill, variant, "avg", "", v["average"]["paper"], v["average"]["calibrated"], ""])
    return rows


def write_tables(results: Mapping[str, Any], out: Path) -> list[Path]:
    """The CSV tables (accuracies and rates as fractions in [0, 1])."""
    paths = []
    cv_header = ["skill", "variant", "teacher", "n_test", "accuracy_paper", "accuracy_calibrated",
                 "threshold_calibrated"]
    for analysis in ("aggregate", "table2a", "table2b"):
        paths.append(_write_csv(out / f"{analysis}.csv", cv_header, _cv_rows(results, analysis)))
    rows3, rows_e = [], []
    for skill, entry in results["skills"].items():
        for t, ex in entry["execution"]["per_teacher"].items():
            for rule in RULES:
                m = entry["monitoring"][rule]["per_teacher"][t]
                rows3.append([skill, t, ex["successes"], ex["trials"], ex["rate"], rule, m["tp"], m["tn"],
                              m["fp"], m["fn"], m["accuracy"], m["baseline"], m["threshold"]])
        for e in entry["executions"]:
            rows_e.append([skill, e["teacher"], e["trial"], json.dumps(e["pose"]), e["success"],
                           e["log_likelihood"], *(e["judged"].get(r) for r in RULES)])
    header3 = ["skill", "teacher", "successes", "trials", "rate", "rule", "tp", "tn", "fp", "fn", "accuracy",
               "baseline", "threshold"]
    paths.append(_write_csv(out / "table3.csv", header3, rows3))
    header_e = ["skill", "teacher", "trial", "pose", "success", "log_likelihood",
                *(f"judged_{r}" for r in RULES)]
    paths.append(_write_csv(out / "executions.csv", header_e, rows_e))
    return paths


def reading(results: Mapping[str, Any]) -> list[str]:
    """A short reading of the results, sentence by sentence, generated from the numbers."""
    out = []
    for skill, entry in results["skills"].items():
        ex = entry["execution"]
        if ex["overall"]["trials"]:
            low = [f"{t} ({r['successes']}/{r['trials']})" for t, r in ex["per_teacher"].items()
                   if r["rate"] < LOW_SUCCESS]
            full = [t for t, r in ex["per_teacher"].items() if r["rate"] == 1.0]
            s = (f"{skill}: executions succeeded in {pct(ex['overall']['rate'])}% of "
                 f"{ex['overall']['trials']} trials")
            s += (f"; low execution success (< {LOW_SUCCESS:.0%}) for {', '.join(low)}" if low
                  else "; no teacher had low execution success")
            s += f"; {len(full)} of {len(ex['per_teacher'])} teachers succeeded every time."
            out.append(s)
            for rule in RULES:
                o = entry["monitoring"][rule]["overall"]
                verdict = "exceeds" if o["accuracy"] > o["baseline"] else "does not exceed"
                out.append(f"{skill}, {rule} threshold: monitoring accuracy {pct(o['accuracy'])}% ({o['fp']} "
                           f"false positives, {o['fn']} false negatives) {verdict} the class-balance "
                           f"baseline of {pct(o['baseline'])}% (always answering the majority outcome).")
        else:
            out.append(f"{skill}: no robot executions in these results.")
        for analysis, name in (("aggregate", "leave-one-teacher-out"), ("table2a", "1-vs-rest"),
                               ("table2b", "within-teacher leave-one-out")):
            parts = []
            for variant, v in entry[analysis].items():
                a = v["average"]
                parts.append(f"{variant} {pct(a['paper'])}% (τp) / {pct(a['calibrated'])}% (τc)")
            out.append(f"{skill}, {name} average recognition: " + "; ".join(parts) + ".")
        poor = [t for t, r in entry["table2a"]["all"]["per_teacher"].items()
                if r["paper"] is not None and r["paper"] < 0.5]
        if poor:
            out.append(f"{skill}: the goal models of {', '.join(poor)} recognised fewer than half of the "
                       "other teachers' demonstrations (τp), i.e. their demonstrations differ from the rest.")
        fallbacks = [t for t, c in entry.get("calibrations", {}).items() if c["fallback"]]
        if fallbacks:
            out.append(f"{skill}: the calibrated threshold fell back to the paper's for "
                       f"{', '.join(fallbacks)}.")
        if entry["dropped"]:
            out.append(f"{skill}: {len(entry['dropped'])} demonstration(s) dropped: " + "; ".join(
                f"{d['teacher']} ({d['reason']})" for d in entry["dropped"]) + ".")
    return out


def judge_lines(results: Mapping[str, Any]) -> list[str]:
    """One line per skill and teacher: the features their goal judge watches and its thresholds."""
    out = []
    for skill, entry in results["skills"].items():
        for t, j in (entry.get("judge") or {}).get("per_teacher", {}).items():
            feats = ", ".join(f"{n} ({'∞' if e is None else f'{e:.1f}'})"
                              for n, e in zip(j["features"], j["effects"]))
            out.append(f"{skill}, {t}: {feats}; end state ≥ {j['end']:.2f}, course ≥ {j['course']:.2f} "
                       f"nats per keyframe, end states likelier than start states, {j['n_states']} states.")
    return out


def _blocks(results: Mapping[str, Any], figures: Sequence[tuple[str, str]]) -> list[tuple]:
    meta = results["meta"]
    blocks: list[tuple] = [
        ("h1", "keylfd study report"),
        ("p", f"Seed {meta['seed']}; keylfd {meta['versions'].get('keylfd')}, numpy "
              f"{meta['versions'].get('numpy')}, scipy {meta['versions'].get('scipy')}, Python "
              f"{meta['versions'].get('python')}. Thresholds: τp (paper) is log τ = "
              f"{meta['threshold_rules']['paper']['goal']:g} (goal) / "
              f"{meta['threshold_rules']['paper']['action']:g} (action); τc (calibrated) is, for goal "
              "models, the goal judge (the end state and the per-keyframe course in the features the "
              "teacher's demonstrations change, each against a threshold from held-out demonstrations: "
              "keylfd.monitoring.judge), for action models "
              f"{meta['threshold_rules']['calibrated'].get('formula', '')}. Accuracies in %; the paper's "
              "columns are the published numbers of the participant paired by position with our teacher "
              "(for layout only; only averages compare)."),
        ("h2", "Headline"), ("ul", summary_lines(results.get("summary") or build_summary(results))),
        ("h2", "Reading"), ("ul", reading(results))]
    if has_benchmark(results):
        blocks += [("h2", "Monitoring benchmark"),
                   ("p", "Every teacher's goal model judges the same robot executions at every pose: the "
                         "scripted expert and failure variants of its keyframes (near misses among them), "
                         "executed and observed as a Table-3 trial, labelled by physics "
                         "(keylfd.study.trials.benchmark)."),
                   ("ul", benchmark_lines(results))]
    watched = judge_lines(results)
    if watched:
        blocks += [("h2", "What each goal judge watches"),
                   ("p", "Features chosen from each teacher's demonstrations alone: those whose mean moves "
                         "between the first and the last goal keyframe by at least 3 pooled standard "
                         "deviations (effect size in brackets; keylfd.hmm.features)."),
                   ("ul", watched)]
    blocks.append(("h2", "Tables"))
    for t in all_tables(results):
        blocks.append(("table", t))
    blocks.append(("h2", "Figures"))
    for path, caption in figures:
        blocks.append(("img", path, caption))
    return blocks


def _md(blocks: list[tuple]) -> str:
    lines: list[str] = []
    for b in blocks:
        if b[0] == "h1":
            lines += [f"# {b[1]}", ""]
        elif b[0] == "h2":
            lines += [f"## {b[1]}", ""]
        elif b[0] == "p":
            lines += [b[1], ""]
        elif b[0] == "ul":
            lines += [f"- {s}" for s in b[1]] + [""]
        elif b[0] == "table":
            t: TextTable = b[1]
            lines += [f"**{t.title}**", "", "| " + " | ".join(t.header) + " |",
                      "|" + "---|" * len(t.header)]
            lines += ["| " + " | ".join(r) + " |" for r in t.rows] + [""]
        elif b[0] == "img":
            lines += [f"![{b[2]}]({b[1]})", "", f"*{b[2]}*", ""]
    return "\n".join(lines)


def _html(blocks: list[tuple]) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html>", "<html><head><meta charset=\"utf-8\"><title>keylfd study report</title>",
             "<style>body{font-family:sans-serif;max-width:70em;margin:auto}table{border-collapse:collapse;"
             "margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
             "td:first-child{text-align:left}img{max-width:100%}</style></head><body>"]
    for b in blocks:
        if b[0] in ("h1", "h2"):
            parts.append(f"<{b[0]}>{e(b[1])}</{b[0]}>")
        elif b[0] == "p":
            parts.append(f"<p>{e(b[1])}</p>")
        elif b[0] == "ul":
            parts.append("<ul>" + "".join(f"<li>{e(s)}</li>" for s in b[1]) + "</ul>")
        elif b[0] == "table":
            t = b[1]
            parts.append(f"<table><caption>{e(t.title)}</caption><tr>"
                         + "".join(f"<th>{e(h)}</th>" for h in t.header) + "</tr>"
                         + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in t.rows)
                         + "</table>")
        elif b[0] == "img":
            parts.append(f"<figure><img src=\"{e(b[1])}\" "
                         f"alt=\"{e(b[2])}\"><figcaption>{e(b[2])}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(results: Mapping[str, Any], out_dir: str | os.PathLike,
                 scenes: SceneOverlay | Sequence[SceneOverlay] | None = None, show: bool = False,
                 console=None, profile: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write the report files to ``out_dir`` (created); returns {name: path}.

    Parameters
    ----------
    results : dict
        From :func:`keylfd.study.results.assemble_results`; checked with
        :func:`~keylfd.study.results.results_schema_check` first.
    scenes : SceneOverlay or list of them, optional
        Camera images with the learned action states to draw over them.
    show : bool
        Also print the tables to the terminal (rich), beside the paper's.
    profile : dict, optional
        A run's :meth:`keylfd.study.profile.Profile.as_dict`: appended to report.md / .html as its
        last section (wall clock: results.json never holds it).
    """
    results_schema_check(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    text = json.dumps(results, indent=1, sort_keys=True, allow_nan=False)
    files["results.json"] = out / "results.json"
    files["results.json"].write_text(text + "\n")
    for p in write_tables(results, out):
        files[p.name] = p
    figures = [("execution.png", report_plots.plot_execution, "Execution success per teacher."),
               ("monitoring.png", report_plots.plot_monitoring,
                "Monitoring outcomes per teacher, both thresholds."),
               ("loglik.png", report_plots.plot_loglik,
                "Goal log-likelihood of successful and failed executions with both thresholds."),
               ("running.png", report_plots.plot_running,
                "Running goal log-likelihood over the observation keyframes of every execution."),
               ("cross_validation.png", report_plots.plot_cross_validation,
                "Table 2 recognition accuracies per teacher.")]
    if has_benchmark(results):
        figures.insert(0, (BENCHMARK_FIGURE, plot_benchmark, BENCHMARK_CAPTION))
    captions = []
    for name, plot, caption in figures:
        files[name] = plot(results, out / name)
        captions.append((name, caption))
    if scenes is not None:
        for k, scene in enumerate([scenes] if isinstance(scenes, SceneOverlay) else list(scenes)):
            name = f"scene_{k}.png"
            files[name] = report_plots.plot_scene(scene, out / name)
            captions.append((name, scene.title))
    blocks = _blocks(results, captions)
    md, page = _md(blocks), _html(blocks)
    if "beyond" in results:  # keylfd study --improve
        from keylfd.study.report.beyond import md_to_html, write_beyond

        text, extra = write_beyond(results["beyond"], out)
        files.update(extra)
        md += "\n\n" + text
        page = page.replace("</body></html>", md_to_html(text) + "\n</body></html>")
    if profile is not None:
        from keylfd.study.profile import markdown
        from keylfd.study.report.beyond import md_to_html

        text = markdown(dict(profile))
        md += "\n\n" + text
        page = page.replace("</body></html>", md_to_html(text) + "\n</body></html>")
    files["report.md"] = out / "report.md"
    files["report.md"].write_text(md)
    files["report.html"] = out / "report.html"
    files["report.html"].write_text(page)
    if show:
        print_tables(results, console)
    return files
