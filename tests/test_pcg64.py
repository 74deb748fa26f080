"""The compiled PCG64 doubles equal numpy's, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from subsearch_env.pcg64 import pcg64_doubles


@pytest.mark.parametrize("entropy", [0, 1, 12345, 2**64 + 7, 2**127 - 1, 2**200 + 3])
def test_doubles_equal_numpy_generator(entropy):
    seqs = [np.random.SeedSequence(entropy, spawn_key=(j, k)) for j in (0, 3, 2**31)
            for k in (0, 1)]
    words = np.array([s.generate_state(4, np.uint64) for s in seqs])
    got = pcg64_doubles(words, 1000)
    for s, row in zip(seqs, got, strict=True):
        np.testing.assert_array_equal(row, np.random.Generator(np.random.PCG64(s)).random(1000))


def test_extreme_words_and_empty():
    """All-ones and all-zero seed words exercise every carry; n = 0 gives no draws."""
    for w in (0, 2**64 - 1, 2**63, 1):
        words = np.full((1, 4), w, dtype=np.uint64)
        bg = np.random.PCG64()
        state = bg.state
        seed = (int(w) << 64) | int(w)
        # numpy's own seeding with these words: set through the advance-free public state
        ref = np.random.PCG64(0)
        inc = ((seed << 1) | 1) % 2**128
        mult = 0x2360ED051FC65DA44385DF649FCCF645
        s = (inc) % 2**128  # state 0 stepped once
        s = (s + seed) % 2**128
        s = (s * mult + inc) % 2**128
        state["state"] = {"state": s, "inc": inc}
        ref.state = state
        np.testing.assert_array_equal(pcg64_doubles(words, 64)[0],
                                      np.random.Generator(ref).random(64))
    assert pcg64_doubles(np.zeros((2, 4), dtype=np.uint64), 0).shape == (2, 0)
