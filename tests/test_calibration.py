"""Tests of the belief calibration measure (train/calibration.py, ``subsearch calibration``):
the statistics on known values and synthetic calibrated sources, the look probability read
from ``info["prob_success"]`` against two other routes to it, and the outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from subsearch_env import SubSearchVectorEnv
from train.calibration import (
    CELL_EDGES,
    _cell_probabilities,
    _outside_of,
    _predicted,
    calibrate,
    calibration_report,
    collect_looks,
    mass_halves,
    ratio,
    reliability_table,
    wilson_interval,
)
from train.cli import main

PNG = b"\x89PNG\r\n\x1a\n"

#: A stationary target drawn from the belief's own model (the Blackwell case of
#: test_evaluate): it rests on the seabed long before t0, the particle filter draws its
#: particles from the same model and never resamples, so the belief is calibrated and does
#: not move between the observation and the look.
STILL = dict(
    mean_current_ms=(0.0, 0.0), randomize=False, initial_velocity_ms=(0.0, 0.0, 0.0),
    mass_excess=0.03, seabed_depth_m=300.0, initial_position_m=(160.0, 160.0, -100.0),
    grid_shape=(8, 8), cell_size_m=40.0, t0_s=600.0, step_s=60.0, drift_dt_s=60.0,
    horizon_steps=24, belief_mode="particle", n_particles=500, resample_threshold=0.0,
    detection_model="definite",
)

#: A cheap benchmark: the preset with a short horizon.
SHORT = dict(horizon_steps=6)


# ------------------------------------------------------------------------------ statistics
@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    [
        (0, 10, 0.0, 0.2775),
        (1, 10, 0.01787, 0.4042),
        (5, 10, 0.2366, 0.7634),
        (10, 10, 0.7225, 1.0),
        (81, 263, 0.2553, 0.3662),  # Newcombe (1998), Table I
    ],
)
def test_wilson_interval_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_wilson_interval_broadcasts_and_empty_bin():
    lo, hi = wilson_interval(np.array([0, 5]), np.array([0, 10]))
    assert lo.tolist() == pytest.approx([0.0, 0.2366], abs=1e-4)
    assert hi.tolist() == pytest.approx([1.0, 0.7634], abs=1e-4)


def _calibrated_source(n=20_000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.beta(0.4, 12.0, n)
    return p, rng.random(n) < p


def test_perfectly_calibrated_source_has_ratio_one_within_ci():
    p, y = _calibrated_source()
    overall = ratio(p, y)
    assert overall["ci"][0] <= 1.0 <= overall["ci"][1]
    assert abs(overall["ratio"] - 1.0) < 0.06
    halves = mass_halves(p, y)
    for half in halves.values():
        assert half["ci"][0] <= 1.0 <= half["ci"][1]
    # each half predicts half of the detections; together they are all the looks
    assert halves["lower"]["predicted"] == pytest.approx(overall["predicted"] / 2, rel=0.01)
    assert halves["lower"]["looks"] + halves["upper"]["looks"] == len(p)
    assert halves["lower"]["p_range"][1] <= halves["upper"]["p_range"][0]
    for binning in ("quantile", "uniform"):
        rows = reliability_table(p, y, 10, binning)
        inside = [r["ci"][0] <= r["mean_predicted"] <= r["ci"][1] for r in rows]
        assert sum(inside) >= len(rows) - 1  # 95% intervals: at most one miss of ten
        assert sum(r["looks"] for r in rows) == len(p)


def test_miscalibrated_source_is_caught():
    p, y = _calibrated_source()
    r = ratio(1.6 * p, y)  # over-confident by 1.6
    assert r["ci"][1] < 1.0 and r["z"] < -5


def test_quantile_bins_hold_equal_counts_and_uniform_bins_their_edges():
    p = np.r_[np.zeros(50), np.linspace(0.01, 0.9, 50)]
    y = np.zeros(100, dtype=bool)
    rows = reliability_table(p, y, 10, "quantile")
    assert [r["looks"] for r in rows] == [10] * 10
    rows = reliability_table(p, y, 10, "uniform")
    assert all(r["lo"] <= r["mean_predicted"] <= r["hi"] for r in rows)
    with pytest.raises(ValueError, match="binning"):
        reliability_table(p, y, 10, "deciles")


def test_predicted_probability_inverts_the_cumulative_success():
    steps = np.array([0.1, 0.0, 0.5, 0.25])
    ps = 1.0 - np.cumprod(1.0 - steps)
    got = _predicted(np.r_[0.0, ps[:-1]], ps)
    assert got == pytest.approx(steps, abs=1e-12)
    assert np.isnan(_predicted([1.0], [1.0])[0])


def test_outside_probability_is_optional_and_scales_the_cells():
    belief = np.array([[0.5, 0.5, 0.0], [0.2, 0.2, 0.6]])
    none = _outside_of({"belief": belief}, {}, 2)
    assert np.isnan(none).all()
    assert _cell_probabilities(belief, none) == pytest.approx(belief)
    out = _outside_of({"outside": np.array([[0.2], [0.5]])}, {}, 2)
    assert out.tolist() == [0.2, 0.5]
    assert _outside_of({}, {"p_outside": np.array([0.1, 0.3])}, 2).tolist() == [0.1, 0.3]
    cells = _cell_probabilities(belief, out)
    assert cells.sum(axis=1) == pytest.approx([0.8, 0.5])


# ------------------------------------------------------------------------------ the looks
def test_look_probability_is_the_envs_expected_reward():
    """Two public routes to the step's detection probability: the increments of
    ``info["prob_success"]`` and the ``reward_mode="expected"`` reward (the belief's
    detection probability of the step times the time-decayed reward, less the cost)."""
    B = 8
    venv = SubSearchVectorEnv(B, "benchmark", reward_mode="expected", **SHORT)
    s = venv.scenario
    rng = np.random.default_rng(0)
    obs, info = venv.reset(seed=3)
    for _ in range(s.horizon_steps):
        ps_old, cost_old = info["prob_success"].copy(), info["cost"].copy()
        actions = rng.integers(0, 9, B)
        obs, reward, term, trunc, info = venv.step(actions)
        frac = (info["elapsed_s"] - s.t0_s) / (s.horizon_s - s.t0_s)
        value = s.detection_reward * (1.0 - frac)
        if value.max() <= 0.0:  # the last step pays nothing: the reward cannot say
            break
        swept = (reward + info["cost"] - cost_old) / value
        p = _predicted(ps_old, info["prob_success"])
        assert p == pytest.approx(swept, rel=1e-9, abs=1e-12)
        assert not (term | trunc).any()


def test_still_belief_agrees_with_the_observed_belief_and_is_calibrated():
    """With a belief that does not move between the observation and the look, the belief
    the policy saw times q is the look's predicted probability; the belief is drawn from the
    target's own model, so the looks are calibrated."""
    looks = collect_looks("paper-neutral", "greedy", episodes=40, seed=0, overrides=STILL,
                          batch=40)
    assert looks.p == pytest.approx(looks.p_seen, abs=1e-6)
    assert not looks.off_grid.any()
    rep = calibration_report(looks)
    lo, hi = rep["overall"]["ci"]
    assert lo <= 1.0 <= hi
    assert rep["cells"]["zero_belief_snapshots"] == 0
    # the belief carries its outside-the-grid chance, and it is right: the target stays on
    assert rep["outside"]["mean_predicted"] < 1e-9 and rep["outside"]["observed"] == 0.0


def test_collect_looks_records_every_step():
    looks = collect_looks("benchmark", "greedy", episodes=5, seed=1, overrides=SHORT, batch=4)
    n = len(looks.p)
    for arr in (looks.episode, looks.step, looks.p_seen, looks.detected, looks.off_grid):
        assert len(arr) == n
    assert set(looks.episode.tolist()) == set(range(5))
    assert looks.step.max() <= 6
    assert ((looks.p >= 0) & (looks.p <= 1)).all()
    # snapshots: one at each reset, one after each step that did not find the target
    assert len(looks.snap_off_grid) == 5 + n - int(looks.detected.sum())
    assert looks.cell_counts.sum() == len(looks.snap_off_grid) * 32 * 32
    assert len(looks.cell_counts) == len(CELL_EDGES) - 1
    assert looks.cell_predicted.sum() == pytest.approx(
        len(looks.snap_off_grid), rel=1e-6)  # each snapshot's cells sum to 1
    assert looks.cell_targets.sum() == int((~looks.snap_off_grid).sum())
    # the same seeds give the same looks; more episodes extend them
    again = collect_looks("benchmark", "greedy", episodes=5, seed=1, overrides=SHORT, batch=5)
    assert np.array_equal(again.p, looks.p) and np.array_equal(again.detected, looks.detected)


def test_multi_sonar_looks():
    looks = collect_looks("benchmark", "greedy", episodes=2, seed=0, sonars=2,
                          overrides=SHORT)
    assert len(looks.p) >= 2 and ((looks.p >= 0) & (looks.p <= 1)).all()
    assert ((looks.p_seen >= 0) & (looks.p_seen <= 1)).all()


def test_bad_inputs():
    with pytest.raises(ValueError, match="episodes"):
        collect_looks(episodes=0)
    with pytest.raises(ValueError, match="n_targets"):
        collect_looks(episodes=1, overrides={"n_targets": 2})
    with pytest.raises(ValueError, match="policy"):
        calibrate(policy="nobody", episodes=1)


# ------------------------------------------------------------------------------ outputs
def test_calibration_writes_json_markdown_and_png(tmp_path):
    res = calibrate("benchmark", "greedy", episodes=6, seed=0, overrides=SHORT, batch=6)
    paths = res.write(tmp_path / "c.json", tmp_path / "c.md", tmp_path / "c.png")
    assert [p.name for p in paths] == ["c.json", "c.md", "c.png"]
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["belief_mode"] == "particle" and data["policy"] == "greedy"
    assert data["episodes"] == 6 and data["binning"] == "quantile"
    for key in ("overall", "halves", "reliability", "cells", "off_grid", "policy_view"):
        assert key in data
    md = (tmp_path / "c.md").read_text()
    assert "observed / predicted" in md and "upper half of predicted mass" in md
    assert (tmp_path / "c.png").read_bytes().startswith(PNG)
    assert not list(tmp_path.glob(".*tmp*"))  # atomic writes leave no temporary file
    assert res.to_json() == calibrate("benchmark", "greedy", episodes=6, seed=0,
                                      overrides=SHORT, batch=3).to_json()


def test_cli(tmp_path, capsys):
    out = tmp_path / "cal.json"
    code = main(["calibration", "--episodes", "3", "--set", "horizon_steps=4",
                 "--set", "belief_mode=particle", "--json", str(out), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "Calibration of the `particle` belief" in text
    assert out.exists() and out.with_suffix(".md").exists() and out.with_suffix(".png").exists()
    assert main(["calibration", "--episodes", "1", "--json", str(tmp_path / "no" / "x.json")]) == 2
