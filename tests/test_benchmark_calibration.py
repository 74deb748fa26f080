"""The benchmark is one to trust: its beliefs are calibrated, its grid holds the target and
the particle filter keeps support where the target is.

CI runs a reduced version (a few dozen episodes: observed detections within the exact
Poisson 95% interval of the prediction); ``SUBSEARCH_FULL=1`` runs the full one (4,000
episodes of the default belief: observed / predicted within [0.9, 1.1] overall and in each
half of predicted mass, greedy's success within 30-70%), whose figures the README shows.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from train.calibration import calibration_report, collect_looks

FULL = os.environ.get("SUBSEARCH_FULL") == "1"
CALIBRATED = {
    "particle": {"belief_mode": "particle"},
    "poisson-ensemble": {"belief_mode": "poisson", "poisson_form": "ensemble"},
}


def _looks(overrides, episodes):
    return collect_looks("benchmark", "greedy", episodes=episodes, seed=0,
                         overrides=overrides)


@pytest.mark.parametrize("mode", sorted(CALIBRATED))
def test_belief_is_calibrated_on_a_reduced_run(mode):
    looks = _looks(CALIBRATED[mode], 60)
    report = calibration_report(looks)
    overall = report["overall"]
    assert overall["observed"] >= 20  # enough detections for the interval to mean something
    lo, hi = overall["ci"]
    assert lo <= 1.0 <= hi, overall
    # the grid holds the target, and the belief says so
    assert report["off_grid"]["looks_fraction"] <= 0.05
    assert report["outside"]["mean_predicted"] <= 0.05


def test_paper_form_is_over_confident_on_the_benchmark():
    """The paper's eq 4-5 ring prior, kept for the paper presets, is not calibrated here:
    its observed / predicted ratio lies below one (the failure the ensemble form fixes)."""
    report = calibration_report(_looks({"belief_mode": "poisson", "poisson_form": "paper"}, 300))
    assert report["overall"]["ci"][1] < 1.0, report["overall"]


def test_particle_filter_keeps_mass_in_the_target_cell():
    """Nonzero belief in the target's cell in at least 99% of the snapshots where the target
    is on the grid."""
    looks = _looks(CALIBRATED["particle"], 60)
    on_grid = int((~looks.snap_off_grid).sum())
    assert on_grid > 500
    assert looks.zero_belief <= 0.01 * on_grid, (looks.zero_belief, on_grid)


@pytest.mark.skipif(not FULL, reason="set SUBSEARCH_FULL=1")
def test_default_belief_is_calibrated_on_the_full_run():
    """The benchmark's own belief (the particle filter), 4,000 episodes: the README's
    figures. (The Poisson ensemble form is closer to calibrated than the paper's but
    over-predicts its low-probability looks; the README shows both.)"""
    n = 4000
    looks = _looks({}, n)
    report = calibration_report(looks)
    for part in (report["overall"], report["halves"]["lower"], report["halves"]["upper"]):
        assert 0.9 <= part["ratio"] <= 1.1, part
    assert 0.3 <= looks.episodes_detected / n <= 0.7  # greedy's success
    assert looks.zero_belief <= 0.01 * int((~looks.snap_off_grid).sum())
    assert np.mean(looks.off_grid) <= 0.05
