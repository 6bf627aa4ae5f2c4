"""The study's seeds: every one derives from the root seed and the identity of the work it seeds.

A seed is :func:`derived_seed` of (root seed, teacher, skill, pose, demonstration / trial, ...), never of
the order work is done in, so results do not depend on the backend, the number of workers or the order
they finish in.  Each stage adds its own fixed offsets (e.g. trial ``k`` of a batch uses ``100 + k``).
"""

from __future__ import annotations

import numpy as np

#: Stable numbers of the skills in derived seeds.
SKILL_CODES = {"touch": 0, "close_box": 1, "pour": 2}


def derived_seed(*parts: int) -> int:
    """A 32-bit seed from integers (root seed, teacher, skill, ...) via SeedSequence: order-free."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])
