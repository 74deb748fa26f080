"""FastCall: the overload of the first call, called directly; checked mode catches a change
of argument types. (conftest.py turns the check on for the whole suite, so every env test
also checks that the core's call sites keep their types.)"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from subsearch_env import SubSearchEnv, SubSearchVectorEnv
from subsearch_env.fastcall import FastCall
from subsearch_env.types import BeliefOut


@njit(cache=False)
def _total(out, scale):  # pragma: no cover (compiled)
    out.belief[:] *= scale
    return out.belief.sum()


def test_fastcall_returns_what_the_kernel_returns():
    call = FastCall(_total)
    out = BeliefOut(np.ones(4), np.zeros(4, dtype=np.float32), np.zeros(1))
    assert call(out, 2.0) == 8.0  # first call: numba's dispatch
    assert call(out, 0.5) == 4.0  # then the overload directly
    assert np.array_equal(out.belief, np.ones(4))


def test_checked_fastcall_rejects_other_types():
    call = FastCall(_total)
    call(BeliefOut(np.ones(4), np.zeros(4, dtype=np.float32), np.zeros(1)), 1.0)
    with pytest.raises(TypeError, match="differ from the types of the first call"):
        call(BeliefOut(np.ones((2, 2)), np.zeros(4, dtype=np.float32), np.zeros(1)), 1.0)


@pytest.mark.parametrize("kwargs", [
    {"belief_mode": "poisson"},
    {"belief_mode": "poisson", "poisson_form": "paper", "action_mode": "cell"},
    {"belief_mode": "particle", "action_mode": "cell"},
    {"belief_mode": "particle", "reward_mode": "expected"},
])
def test_core_call_sites_keep_their_types(kwargs):
    """Episodes with resets and autoresets, every call typed (FastCall.check)."""
    assert FastCall.check
    env = SubSearchEnv("benchmark", **kwargs)
    venv = SubSearchVectorEnv(3, "benchmark", **kwargs)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    venv.reset(seed=0)
    for _ in range(40):
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            env.reset()
        venv.step(rng.integers(venv.single_action_space.n, size=3))


def test_an_env_with_bound_kernels_pickles_and_steps_on_alike():
    import pickle

    env = SubSearchEnv("benchmark", belief_mode="poisson")
    env.reset(seed=0)
    env.step(0)
    copy = pickle.loads(pickle.dumps(env))
    for a in (1, 2, 3):
        mine, theirs = env.step(a), copy.step(a)
        assert np.array_equal(mine[0]["belief"], theirs[0]["belief"])
        assert mine[1:4] == theirs[1:4]
