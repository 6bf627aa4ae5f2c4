"""Shared test set-up.

MuJoCo picks its OpenGL backend when it is first imported, so the headless EGL
backend must be chosen before any test module imports it.

``reduced_study``: the one reduced study on worker processes that every end-to-end study test reads (the
results layout, the report, reproducibility in-process and on Ray), run once per test session.
"""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def reduced_study(tmp_path_factory):
    """(out_dir, StudyRun) of the reduced study on 2 worker processes, its report written to out_dir.

    Read-only: a test that needs another study runs its own.
    """
    import warnings

    from keylfd.study.report.write import write_report
    from keylfd.study.run import run_study

    from _reduced_study import reduced_study_settings

    config, profiles = reduced_study_settings()
    out = tmp_path_factory.mktemp("reduced_study")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run = run_study(config, out, jobs=2, progress=False, profiles=profiles)
        write_report(run.results, out)
    return out, run
