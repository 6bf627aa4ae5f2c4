"""How the goal model's ridge sets the scale of held-out log-likelihoods (run by hand).

For each teacher's session store written by ``keylfd study --out DIR`` (``DIR/sessions/*.sqlite``),
leave one demonstration out, learn the goal model (BIC, ``--restarts``) on the rest with each
``reg_covar``, and print the median held-out log-likelihood per teacher.

    .venv/bin/python benchmarks/goal_ridge.py report/sessions --skill close_box [--teachers 4]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

from keylfd.errors import KeylfdError
from keylfd.hmm import select_bic
from keylfd.teach.store import Store


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sessions", type=Path, help="folder of per-teacher session stores (*.sqlite)")
    parser.add_argument("--skill", default="close_box")
    parser.add_argument("--teachers", type=int, default=4, help="how many teachers' stores to use")
    parser.add_argument("--restarts", type=int, default=3)
    parser.add_argument("--ridges", default="1e-3,1e-2,1e-1,0.5")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    stores = sorted(args.sessions.glob("*.sqlite"))[: args.teachers]
    sets = {}
    for db in stores:
        with Store(db, recover=False) as store:
            try:
                sets[db.stem] = store.to_demoset(skill=args.skill).goal_sequences()
            except KeylfdError as err:
                print(f"{db.name}: skipped ({err})")
    print(f"{args.skill}: teachers {', '.join(sets)}")
    for ridge in (float(r) for r in args.ridges.split(",")):
        medians = []
        for seqs in sets.values():
            held_out = []
            for i in range(len(seqs)):
                model, _ = select_bic(seqs[:i] + seqs[i + 1:], restarts=args.restarts, random_state=0,
                                      reg_covar=ridge)
                held_out.append(model.score(seqs[i]))
            medians.append(float(np.median(held_out)))
        print(f"reg_covar={ridge:g}: median held-out log-likelihood per teacher {np.round(medians, 0).tolist()}")


if __name__ == "__main__":
    main()
