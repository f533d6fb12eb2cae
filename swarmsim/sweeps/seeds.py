"""Seeds of a sweep's trials: one rule, independent of workers, engine and order."""

from __future__ import annotations

import hashlib

import numpy as np


def _key_word(part: int | str) -> int:
    if isinstance(part, (bool, np.bool_)):
        raise TypeError("seed key parts must be ints or strings, not bool")
    if isinstance(part, (int, np.integer)):
        if part < 0:
            raise ValueError(f"seed key ints must be >= 0 (got {part})")
        return int(part)
    if isinstance(part, str):
        return int.from_bytes(hashlib.sha256(part.encode()).digest()[:8], "little")
    raise TypeError(f"seed key parts must be ints or strings (got {type(part).__name__})")


def derive_seed(base_seed: int, *key: int | str) -> int:
    """The seed of the trial named by ``key`` under ``base_seed``.

    Rule: ``SeedSequence(base_seed, spawn_key=words).generate_state(1, uint64)[0] >> 1``
    where each key part becomes one word: a non-negative int as itself, a string as the
    first 8 bytes (little-endian) of its SHA-256. The result is an int in [0, 2**63).
    Example: trial k of row "4*" of case 1 is ``derive_seed(base, 1, "4*", k)``.
    """
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)) or base_seed < 0:
        raise ValueError(f"base seed must be an integer >= 0 (got {base_seed!r})")
    words = tuple(_key_word(p) for p in key)
    state = np.random.SeedSequence(int(base_seed), spawn_key=words).generate_state(1, np.uint64)
    return int(state[0]) >> 1

