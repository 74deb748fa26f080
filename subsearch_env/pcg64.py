"""numpy's PCG64 doubles, many generators at once, compiled.

``pcg64_doubles(words, n)[e]`` equals ``Generator(PCG64(seq_e)).random(n)`` where ``words[e]``
is ``seq_e.generate_state(4, np.uint64)`` (the only thing PCG64 asks of its seed sequence):
the same 128-bit LCG, the same XSL-RR output and the same 53-bit conversion as numpy's
``pcg64.h`` (``tests/test_pcg64.py`` checks it against numpy). An episode's uniforms are all
``random()`` / ``uniform(lo, hi)`` doubles, each one 64-bit output, so a whole batch of
episodes draws its numbers in one call instead of creating a ``Generator`` per episode.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# PCG_DEFAULT_MULTIPLIER_128, as (high, low) 64-bit words
_MUL_HI = np.uint64(0x2360ED051FC65DA4)
_MUL_LO = np.uint64(0x4385DF649FCCF645)
_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S64_MINUS = np.uint64(63)
_S58 = np.uint64(58)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_TO_DOUBLE = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, nogil=True, inline="always")
def _mul_hi64(a, b):  # pragma: no cover (compiled)
    """The high 64 bits of the 128-bit product a * b (uint64 halves)."""
    a_lo, a_hi = a & _M32, a >> _S32
    b_lo, b_hi = b & _M32, b >> _S32
    lo_lo = a_lo * b_lo
    mid1 = a_hi * b_lo + (lo_lo >> _S32)
    mid2 = a_lo * b_hi + (mid1 & _M32)
    return a_hi * b_hi + (mid1 >> _S32) + (mid2 >> _S32)


@njit(cache=True, nogil=True, inline="always")
def _step(s_hi, s_lo, i_hi, i_lo):  # pragma: no cover (compiled)
    """state * multiplier + increment (mod 2**128)."""
    lo = s_lo * _MUL_LO
    hi = _mul_hi64(s_lo, _MUL_LO) + s_hi * _MUL_LO + s_lo * _MUL_HI
    new_lo = lo + i_lo
    carry = _ONE if new_lo < lo else np.uint64(0)
    return hi + i_hi + carry, new_lo


@njit(cache=True, nogil=True, inline="always")
def _output(s_hi, s_lo):  # pragma: no cover (compiled)
    """XSL-RR: rotate (high ^ low) right by the top 6 bits of the state."""
    x = s_hi ^ s_lo
    rot = s_hi >> _S58
    return (x >> rot) | (x << ((np.uint64(64) - rot) & _S64_MINUS))


@njit(cache=True, nogil=True)
def pcg64_doubles(words, n):  # pragma: no cover (compiled)
    """(E, n) doubles in [0, 1): the first n ``random()`` of each seeded PCG64.

    words: (E, 4) uint64, ``SeedSequence.generate_state(4, np.uint64)`` of each generator
    (numpy seeds the state with words 0-1 and the stream with words 2-3, high word first).
    """
    out = np.empty((words.shape[0], n))
    for e in range(words.shape[0]):
        # pcg_setseq_128_srandom_r: inc = (seq << 1) | 1; state = 0; step; += seed; step
        seq_hi, seq_lo = words[e, 2], words[e, 3]
        i_hi = (seq_hi << _ONE) | (seq_lo >> _S64_MINUS)
        i_lo = (seq_lo << _ONE) | _ONE
        s_hi, s_lo = _step(np.uint64(0), np.uint64(0), i_hi, i_lo)
        lo = s_lo + words[e, 1]
        carry = _ONE if lo < s_lo else np.uint64(0)
        s_hi, s_lo = s_hi + words[e, 0] + carry, lo
        s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
        for k in range(n):  # random(): step, then output, top 53 bits
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            out[e, k] = (_output(s_hi, s_lo) >> _S11) * _TO_DOUBLE
    return out
