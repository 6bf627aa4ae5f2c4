"""The report's beyond-the-paper part: sections and figures from ``results["beyond"]``.

The sections are markdown (headings, paragraphs, pipe tables, bullet lists,
images, ``**bold**`` and ``` `code` ```); :func:`md_to_html` renders exactly
that subset for report.html.
"""

from __future__ import annotations

import html
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from keylfd.study.report import improve as improve_report
from keylfd.study.report import online as online_report
from keylfd.study.report import precondition

FIGURES = (("early_stop.png", "early_stop", online_report.plot_early,
            "The goal judge's running course score minus its progress threshold at each observation "
            "(below 0: alarm)."),
           ("retry.png", "retry", online_report.plot_retry,
            "Execution success in one try (Table 3) and within k tries, per teacher."),
           ("improvement.png", "improvement", improve_report.plot_before_after,
            "Execution success per teacher before and after self-improvement (same scenes)."))


def beyond_markdown(beyond: Mapping[str, Any]) -> str:
    """All four sections, in the issue's order."""
    s = beyond["settings"]
    head = ["# Beyond the paper", "",
            "Same teachers, demonstrations and scenes as above; every change is in the learner. Retry: at "
            f"most {s['tries']} plans, done when `{s['retry_rule']}` accepts (`judge`: the goal judge). "
            f"Self-improvement: {s['rounds']} rounds x {s['per_round']} practice executions, kept when "
            f"`{s['judge']}` accepts.", ""]
    return ("\n".join(head) + "\n" + online_report.markdown(beyond["early_stop"], beyond["retry"], s["tries"])
            + "\n\n" + improve_report.markdown(beyond["improvement"]) + "\n"
            + precondition.markdown(beyond["precondition"]))


def write_beyond(beyond: Mapping[str, Any], out: Path) -> tuple[str, dict[str, Path]]:
    """Figures into ``out``; returns (the markdown of the sections with the figures, {name: path})."""
    files: dict[str, Path] = {}
    text = beyond_markdown(beyond)
    for name, key, plot, caption in FIGURES:
        files[name] = plot(beyond[key], out / name)
        text += f"\n![{caption}]({name})\n\n*{caption}*\n"
    return text, files


def _inline(text: str) -> str:
    out = html.escape(text)
    out = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", out)
    out = re.sub(r"`(.+?)`", r"<code>\1</code>", out)
    return re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<i>\1</i>", out)


def md_to_html(text: str) -> str:
    """HTML of the markdown subset the sections use (see the module docstring)."""
    parts: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line:
            i += 1
        elif m := re.match(r"(#{1,4}) (.*)", line):
            level = len(m.group(1))
            parts.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
            i += 1
        elif m := re.match(r"!\[(.*)\]\((.*)\)$", line):
            parts.append(f"<figure><img src=\"{html.escape(m.group(2))}\" alt=\"{html.escape(m.group(1))}\">"
                         "</figure>")
            i += 1
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
                if not all(re.fullmatch(r":?-+:?", c) for c in cells):
                    rows.append(cells)
                i += 1
            tags = ["th" if r == 0 else "td" for r in range(len(rows))]
            body = "".join("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>"
                           for tag, cells in zip(tags, rows))
            parts.append(f"<table>{body}</table>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            parts.append("<ul>" + "".join(items) + "</ul>")
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not re.match(r"(#|\||- |!\[)", lines[i]):
                para.append(lines[i].strip())
                i += 1
            parts.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(parts)
