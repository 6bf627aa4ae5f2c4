"""Step 5 of the study: the report, written from the ``results`` dict alone (no simulator).

- :mod:`~keylfd.study.report.write`: results.json, CSV tables, figures, report.md and report.html;
- :mod:`~keylfd.study.report.summary`: the headline block ``results["summary"]``;
- :mod:`~keylfd.study.report.tables`: Tables 2 and 3, the planners' and causes' tables, beside the paper;
- :mod:`~keylfd.study.report.plots`, :mod:`~keylfd.study.report.overlay`: the figures;
- one module per later stage's section: :mod:`~keylfd.study.report.benchmark`,
  :mod:`~keylfd.study.report.beyond` with :mod:`~keylfd.study.report.online`,
  :mod:`~keylfd.study.report.improve` and :mod:`~keylfd.study.report.precondition`.
"""
