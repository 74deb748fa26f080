"""Thread policy (subsearch_env.threads): results never depend on it, envs run safely in
several processes at once, and the settings are validated."""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
from queue import Empty

import numba
import numpy as np
import pytest

import subsearch_env
from subsearch_env import SubSearchVectorEnv, threads
from subsearch_env.drift import simulate as drift_simulate

STEPS = 12


def episodes(belief_mode: str, seed: int, threads_: int | None = None) -> list[np.ndarray]:
    """Observations, rewards and episode ends of 8 sub-envs (enough for the threaded belief
    kernels; with particles, 8,000 of them: the threaded drift too) under fixed actions."""
    kw = {"belief_mode": belief_mode, "n_particles": 1000} if belief_mode == "particle" else {}
    env = SubSearchVectorEnv(8, "benchmark", threads=threads_, **kw)
    obs, _ = env.reset(seed=seed)
    out = [obs["belief"]]
    actions = np.random.default_rng(seed).integers(env.single_action_space.n, size=(STEPS, 8))
    for a in actions:
        obs, reward, term, trunc, _ = env.step(a)
        out += [obs["belief"], obs["position"], reward, term, trunc]
    return out


def _worker(queue, belief_mode: str, seed: int) -> None:  # pragma: no cover (child)
    queue.put((seed, episodes(belief_mode, seed)))


def same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("belief_mode", ["poisson", "particle"])
def test_two_processes_at_once_give_the_episodes_of_one_alone(belief_mode):
    # Alone, in this process (this also starts its threading layer before the fork, the
    # SubprocVecEnv / AsyncVectorEnv situation on Linux).
    alone = {s: episodes(belief_mode, s) for s in (3, 4)}
    # GNU OpenMP (numba's "omp" layer, only if the user chose it) aborts a forked child.
    fork_ok = sys.platform != "win32" and threads.info()["layer"] != "omp"
    ctx = mp.get_context("fork" if fork_ok else "spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(queue, belief_mode, s)) for s in (3, 4)]
    for p in procs:
        p.start()
    got = {}
    deadline = time.monotonic() + 120.0
    try:
        while len(got) < len(procs) and time.monotonic() < deadline:
            try:
                seed, result = queue.get(timeout=0.5)
                got[seed] = result
            except Empty:
                if all(p.exitcode not in (None, 0) for p in procs):
                    break  # both died
    finally:
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():  # a hang: fail instead of waiting forever
                p.kill()
    assert [p.exitcode for p in procs] == [0, 0]
    for s in (3, 4):
        assert same(got[s], alone[s]), f"seed {s}: episodes differ from the run alone"


@pytest.mark.parametrize("belief_mode", ["poisson", "particle"])
def test_thread_count_does_not_change_episodes(belief_mode):
    assert same(episodes(belief_mode, 5, threads_=1), episodes(belief_mode, 5))


def test_simulate_threads_and_top_level_names():
    assert subsearch_env.simulate is drift_simulate
    assert subsearch_env.Trajectories is type(drift_simulate("paper-neutral", 10, 60.0))
    a = subsearch_env.simulate("paper-drift", 3000, 1800.0, seed=2, threads=1)
    b = subsearch_env.simulate("paper-drift", 3000, 1800.0, seed=2)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_threads_argument_is_validated(bad):
    with pytest.raises(ValueError, match="threads="):
        SubSearchVectorEnv(2, "benchmark", threads=bad)
    with pytest.raises(ValueError, match="threads="):
        drift_simulate("paper-neutral", 10, 60.0, threads=bad)


def test_environment_variable_caps_the_default(monkeypatch):
    monkeypatch.setenv(threads.ENV_VAR, "1")
    assert threads.default_threads() == 1
    with threads.limit(None) as n:
        assert n == 1 and numba.get_num_threads() == 1
    monkeypatch.setenv(threads.ENV_VAR, "zero")
    with pytest.raises(ValueError, match=threads.ENV_VAR):
        threads.default_threads()
    monkeypatch.delenv(threads.ENV_VAR)
    assert threads.default_threads() == numba.get_num_threads()


def test_limit_restores_the_count():
    before = numba.get_num_threads()
    with threads.limit(1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before


@pytest.mark.skipif(
    "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ,
    reason="the user chose numba's threading layer",
)
def test_the_spinning_openmp_layer_is_not_preferred():
    episodes("particle", 0)  # a parallel kernel has run
    info = threads.info()
    assert info["priority"] == threads.PRIORITY
    assert info["layer"] in ("tbb", "workqueue")
    if threads._tbb_library() is not None:  # the tbb wheel is installed: it is used
        assert info["layer"] == "tbb"
