"""The settings of the shared reduced study (the ``reduced_study`` fixture of tests/conftest.py)."""

from __future__ import annotations


def reduced_study_settings():
    """(config, profiles): ``quick_config(seed=3)``, with T1 as it is and a T2 who leans over the box at
    pose 1's goal-only demonstration (so one demonstration is dropped)."""
    from keylfd.study.collect.teachers import teacher, with_profile
    from keylfd.study.run import quick_config

    return quick_config(seed=3), (teacher("T1"), with_profile(teacher("T2"), lean_over=1))
