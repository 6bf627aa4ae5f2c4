"""Goal-judge variants on a finished study's demonstrations and monitoring benchmark (run by hand).

Each teacher's judge is refitted from that teacher's goal demonstrations of each skill (all kinds,
as the study's skills learn it, from ``DIR/sessions/*.sqlite``) with each variant's ridge, feature
selection, margin and deciding parts, and judges the study's benchmark executions
(``DIR/benchmark_observations.npz``, labelled by physics).  Prints, per variant and skill, the median
and lowest per-teacher AUC of the judge's margin, the pooled accuracy of its verdicts, the share of
the other teachers' demonstrations it accepts (like Table 2(a)) and the share of each benchmark
variant it accepts.  No failure label is used to fit anything.  Usage::

    MUJOCO_GL=egl python benchmarks/judge_variants.py DIR [--variants JSON] [--skills close_box pour]

``JSON`` is a list of objects with any of ``name``, ``reg_covar``, ``min_effect``, ``min_features``,
``max_features``, ``statistic``,
``rel_margin``, ``abs_margin``, ``parts``, ``floor`` (default: the variants the README's table reports).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from keylfd.heldout import MarginRule
from keylfd.hmm.features import FeatureSelection
from keylfd.monitoring.judge import GoalJudge, JudgeRule
from keylfd.perception import FEATURE_NAMES
from keylfd.study.run import read_sessions
from keylfd.study.trials.benchmark import roc_auc

#: The README's table (issue 19): the goal model's ridge, the first judge (end and course), the default
#: (the change part added), the robust selection, then the default's ridge, effect and parts varied.
DEFAULT_VARIANTS = [
    {"name": "goal model's ridge 1e-3, end + course", "reg_covar": 1e-3, "parts": ["end", "course"]},
    {"name": "end + course (the first judge)", "parts": ["end", "course"]},
    {"name": "end + course + change (default)"},
    {"name": "default, effect 3", "min_effect": 3.0},
    {"name": "default, medians, effect 3", "statistic": "median", "min_effect": 3.0},
    {"name": "default, ridge 0.1", "reg_covar": 0.1},
    {"name": "default, ridge 1", "reg_covar": 1.0},
    {"name": "default, end + change", "parts": ["end", "change"]},
    {"name": "default, pi and zeta floored", "floor": True},
]


def rule_of(v: dict) -> JudgeRule:
    default = JudgeRule()
    sel, margin = default.selection, default.margin
    selection = FeatureSelection(**{k: v.get(k, getattr(sel, k))
                                    for k in ("min_effect", "min_features", "max_features", "statistic")})
    return JudgeRule(selection,
                     MarginRule(margin.max_folds, v.get("rel_margin", margin.rel_margin),
                                v.get("abs_margin", margin.abs_margin)),
                     floor=bool(v.get("floor", default.floor)), parts=tuple(v.get("parts", default.parts)),
                     reg_covar=v.get("reg_covar", default.reg_covar))


def load(directory: Path, skills: list[str]) -> tuple[dict, dict]:
    """({(teacher, skill): goal sequences}, {skill: [(observations, success, variant)]})."""
    bench = np.load(directory / "benchmark_observations.npz", allow_pickle=False)
    runs: dict[str, list] = {s: [] for s in skills}
    for key in bench.files:
        skill, _pose, _index, variant, success = key.split("/")
        if skill in runs:
            runs[skill].append((bench[key], bool(int(success)), variant))
    teachers, ds = read_sessions(directory)
    demos = {(t, s): ds.filter(teacher=t, skill=s).goal_sequences(include_goal_only=True)
             for t in teachers for s in skills}
    return demos, runs


def evaluate(rule: JudgeRule, skill: str, demos: dict, runs: list, seed: int) -> dict:
    teachers = sorted(t for (t, s) in demos if s == skill)
    labels = np.array([r[1] for r in runs])
    judges = {t: GoalJudge.fit(demos[(t, skill)], random_state=seed, rule=rule) for t in teachers}
    aucs, correct, by_variant, others, watched = [], [], {}, [], {}
    for t, j in judges.items():
        margins, verdicts = [], []
        for obs, _ok, variant in runs:
            parts = j.parts(obs) if len(obs) else None
            margins.append(-np.inf if parts is None else min(parts[p].score - parts[p].threshold
                                                            for p in rule.parts))
            verdicts.append(parts is not None and j.accepts(parts))
            by_variant.setdefault(variant, []).append(verdicts[-1])
        aucs.append(roc_auc(np.array(margins), labels))
        correct.append(float(np.mean(np.array(verdicts) == labels)))
        others += [j.accepts(j.parts(x)) for u in teachers if u != t for x in demos[(u, skill)]]
        watched[t] = j.features.names(FEATURE_NAMES)
    return {"median_auc": float(np.median(aucs)), "min_auc": float(np.min(aucs)), "aucs": aucs,
            "accuracy": float(np.mean(correct)), "other_teachers_accepted": float(np.mean(others)),
            "accepted_by_variant": {v: float(np.mean(a)) for v, a in sorted(by_variant.items())},
            "features": watched}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--variants", type=json.loads, default=DEFAULT_VARIANTS)
    ap.add_argument("--skills", nargs="+", default=["close_box", "pour"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write every figure here")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    demos, runs = load(args.dir, args.skills)
    out = []
    for v in args.variants:
        for skill in args.skills:
            r = evaluate(rule_of(v), skill, demos, runs[skill], args.seed)
            out.append({"variant": v, "skill": skill, **r})
            print(f"{v.get('name', v)} | {skill}: median AUC {r['median_auc']:.2f} "
                  f"(lowest {r['min_auc']:.2f}), "
                  f"accuracy {r['accuracy']:.1%}, other teachers' demonstrations accepted "
                  f"{r['other_teachers_accepted']:.1%}; accepted by variant "
                  + ", ".join(f"{k} {a:.0%}" for k, a in r["accepted_by_variant"].items()), flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
