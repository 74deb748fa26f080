"""Tests for subsearch_env.plots on synthetic trajectories (no drift model needed)."""

from __future__ import annotations

import os
import stat
from types import SimpleNamespace

import numpy as np
import pytest

from subsearch_env.plots import atomic_output, final_cell_counts, plot_drift, save_figure
from subsearch_env.scenario import load_scenario

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def fake_trajectories(scenario, n=300, n_times=13, hours=1.0, sink=False, seed=1):
    """Straight-line drift from the last known position with a random velocity per particle."""
    rng = np.random.default_rng(seed)
    times = np.linspace(0.0, hours * 3600.0, n_times)
    speed = rng.uniform(0.05, 0.30, n)
    heading = rng.uniform(0, 2 * np.pi, n)
    vel = np.zeros((n_times, n, 3))
    vel[:, :, 0] = speed * np.cos(heading)
    vel[:, :, 1] = speed * np.sin(heading)
    if sink:
        vel[:, :, 2] = -1.0
    pos = np.asarray(scenario.initial_position_m) + times[:, None, None] * vel
    resting = np.zeros((n_times, n), dtype=bool)
    if sink:
        bed = -scenario.seabed_depth_m
        resting = pos[:, :, 2] <= bed
        pos[:, :, 2] = np.maximum(pos[:, :, 2], bed)
    return SimpleNamespace(times_s=times, positions=pos, velocities=vel, resting=resting)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper-neutral")


def test_plot_drift_writes_png_with_titles(tmp_path, scenario):
    traj = fake_trajectories(scenario)
    out = tmp_path / "drift.png"
    fig = plot_drift(traj, scenario, path=out, max_tracks=50)
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 10_000
    assert "paper-neutral" in fig._suptitle.get_text()
    assert "1 h" in fig._suptitle.get_text()
    titles = [ax.get_title() for ax in fig.axes]
    for tag in ("(a)", "(b)", "(c)", "(d)"):
        assert any(t.startswith(tag) for t in titles), titles
    xoy = next(ax for ax in fig.axes if ax.get_title().startswith("(b)"))
    assert "km" in xoy.get_xlabel() and "km" in xoy.get_ylabel()
    # the last known position is inside the XOY view
    x0, y0 = (v / 1000.0 for v in scenario.initial_position_m[:2])
    assert xoy.get_xlim()[0] < x0 < xoy.get_xlim()[1]
    assert xoy.get_ylim()[0] < y0 < xoy.get_ylim()[1]
    # no temporary files left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drift.png"]


def test_track_sample_is_bounded(scenario):
    traj = fake_trajectories(scenario, n=400)
    fig = plot_drift(traj, scenario, max_tracks=25)
    ax3d = next(ax for ax in fig.axes if ax.get_title().startswith("(a)"))
    assert len(ax3d.get_lines()) == 25
    assert "25 of 400" in ax3d.get_title()


def test_sinking_case_shows_seabed(scenario):
    sc = scenario.replace(seabed_depth_m=2000.0)
    traj = fake_trajectories(sc, sink=True, hours=1.0)  # 1 m/s down: reaches 2,000 m
    fig = plot_drift(traj, sc)
    xoz = next(ax for ax in fig.axes if ax.get_title().startswith("(c)"))
    assert xoz.get_ylim()[0] <= -2.0
    assert any(line.get_label() == "seabed" for line in xoz.get_lines())
    dens = next(ax for ax in fig.axes if ax.get_title().startswith("(d)"))
    assert "100% on seabed" in dens.get_title()


def test_final_cell_counts(scenario):
    g = scenario.cell_size_m
    xy = np.array([[0.5 * g, 0.5 * g], [0.7 * g, 0.2 * g], [3.5 * g, 1.5 * g], [-10.0, 5.0]])
    counts, xe, ye = final_cell_counts(xy, scenario)
    assert counts.shape == scenario.grid_shape
    assert counts[0, 0] == 2 and counts[3, 1] == 1 and counts.sum() == 3
    assert xe[-1] == pytest.approx(scenario.extent_m[0])
    assert ye[-1] == pytest.approx(scenario.extent_m[1])


def test_bad_input_raises(scenario):
    traj = fake_trajectories(scenario)
    with pytest.raises(ValueError, match="max_tracks"):
        plot_drift(traj, scenario, max_tracks=0)
    bad = SimpleNamespace(times_s=traj.times_s, positions=traj.positions[:, :, :2])
    with pytest.raises(ValueError, match="positions"):
        plot_drift(bad, scenario)
    bad = SimpleNamespace(times_s=traj.times_s[:-1], positions=traj.positions)
    with pytest.raises(ValueError, match="times_s"):
        plot_drift(bad, scenario)
    with pytest.raises(ValueError, match="positions"):
        plot_drift(SimpleNamespace(times_s=traj.times_s), scenario)


def test_save_figure_is_atomic(tmp_path, scenario):
    from matplotlib.figure import Figure

    out = tmp_path / "fig.png"
    out.write_bytes(b"old")
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    save_figure(fig, out)
    assert out.read_bytes()[:8] == PNG_SIGNATURE
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~mask
    # a failing write leaves the old file and no temporary file
    out.write_bytes(b"old")
    with pytest.raises(ValueError):
        save_figure(fig, tmp_path / "fig.notaformat")
    with pytest.raises(RuntimeError), atomic_output(out) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("boom")
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]
    with pytest.raises(ValueError, match="does not exist"):
        save_figure(fig, tmp_path / "missing" / "fig.png")
