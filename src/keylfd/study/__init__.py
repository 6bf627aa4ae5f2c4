"""The simulated user study of the paper's Sec. 5-6, and what goes beyond it (issue 7).

The pipeline, in the order :func:`keylfd.study.run.run_study` runs it:

1. :mod:`~keylfd.study.collect`: simulated naive teachers give their demonstrations through the
   teaching session (one session store per teacher);
2. :mod:`~keylfd.study.crossval`: cross-validation of the learned models (Tables 2a/2b) and each
   teacher's calibrated thresholds;
3. :mod:`~keylfd.study.trials`: robot trials of every teacher's skill (Table 3), their monitoring,
   failure causes, every planner, and the monitoring benchmark;
4. :mod:`~keylfd.study.beyond`: with ``--improve``, online early stop, retry, self-improvement and
   pre-condition trials on the same teachers and scenes;
5. :mod:`~keylfd.study.results` assembles the ``results`` dict and :mod:`~keylfd.study.report`
   writes results.json, tables, figures and report.md / report.html from it.

Shared by every stage: :mod:`~keylfd.study.parallel` (the backend work units are mapped over) and
:mod:`~keylfd.study.seeds` (every seed derives from the work's identity, never from its order).
:mod:`~keylfd.study.paper` holds the paper's numbers printed beside ours.
Only ``collect``, ``trials`` and the trial runners of ``beyond`` drive the simulator; ``crossval``
and ``report`` work on demonstrations and results alone.
"""
