"""Named random streams: every random draw of the world comes from ``stream(seed, purpose, index…)``.

Streams are independent of the order in which they are used, so the same seed gives byte-identical
output and adding a sapling or a session leaves the others unchanged.
"""

from __future__ import annotations

import numpy as np


def stream(seed: int, *tag: str | int) -> np.random.Generator:
    """The generator of one purpose, seeded by the run seed and a tag of strings and ints."""
    words = [int(seed)]
    for t in tag:
        if isinstance(t, (int, np.integer)):
            words.append(int(t))
        else:
            words.append(sum(ord(c) * 131**i for i, c in enumerate(str(t))) % (1 << 32))
    return np.random.default_rng(words)
