"""Shared helpers of the environment tests: a stationary-target scenario and closed forms
computed here, independently of the package (eq 4-5 by hand, Koopman q, eq 11 cost)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy import stats

os.environ.setdefault("MPLBACKEND", "Agg")  # render_mode="human" must not open a window

from subsearch_env.fastcall import FastCall  # noqa: E402

FastCall.check = True  # every kernel call of the suite is typed against its first call


@pytest.fixture(autouse=True, scope="session")
def _sb3_log_folder_in_pytest_tmp(tmp_path_factory):
    """The tests that train an SB3 model of their own without a logger (as a user's code
    would) get SB3's default log folder under pytest's temp dir, not the system's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
        yield

#: Overrides of paper-neutral that make the target and the forecast stand still: no current,
#: no perturbation, no initial velocity, neutral buoyancy at the start depth.
STATIONARY = dict(
    scenario="paper-neutral",
    mean_current_ms=(0.0, 0.0),
    perturbation_speed_ms=(0.0, 0.0),
    randomize=False,
    initial_velocity_ms=(0.0, 0.0, 0.0),
    mass_excess=0.0,
)


def prior_ref(nx: int, ny: int, cx: int, cy: int, t_s: float, t0_s: float, mp: float):
    """Eq 4-5 from scratch: Poisson(k; m_p + ln(t/t0)) / N_k, flat (ix + nx * iy), sum 1."""
    lam = mp + math.log(t_s / t0_s)
    iy, ix = np.mgrid[0:ny, 0:nx]
    k = (np.abs(ix - cx) + np.abs(iy - cy)).ravel()
    n_k = np.bincount(k)
    p = stats.poisson.pmf(k, lam) / n_k[k]
    return p / p.sum()


def koopman_q(sweep_width_m: float, speed_ms: float, step_s: float, cell_m: float) -> float:
    """q = 1 - exp(-W L / A) for one sweep: track L = speed * t_i inside a cell of area A."""
    return 1.0 - math.exp(-sweep_width_m * speed_ms * step_s / cell_m**2)


def cost_ref(key: str) -> float:
    """Eq 11: C_i = (C1 + C2) / sum over the detection group, from the catalog's raw costs."""
    from subsearch_env.sensors import load_catalog

    cat = load_catalog()
    group = [e for e in cat.values() if e.function == cat[key].function]
    total = sum(e.purchase_cost_usd + e.maintenance_cost_usd for e in group)
    return (cat[key].purchase_cost_usd + cat[key].maintenance_cost_usd) / total
