"""Figures of Monte Carlo drift results, in the style of the paper's Figs 4-7 (§4.2).

:func:`plot_drift` draws one 2 x 2 figure from a drift run
(:class:`subsearch_env.drift.Trajectories`, or anything with the same fields):

(a) a 3-D cloud of a sample of tracks (paper Fig 4, Fig 7),
(b) the XOY projection of every trajectory point, coloured by time (paper Fig 5, top),
(c) the XOZ projection: depth against x (paper Fig 5, bottom; Fig 7 for a sinking case),
(d) the final-position distribution: the fraction of particles per cell of the scenario's
    search grid (``cell_size_m``), with the last known position marked (paper Fig 6).

Axes are in km (the paper's units); the data are SI metres in the local frame (x east,
y north, z up, z = 0 at the sea surface). Matplotlib runs on the non-interactive Agg
backend through :class:`matplotlib.figure.Figure`, so no display is needed and the global
pyplot state is never touched.

:func:`save_figure` writes a figure atomically; :func:`atomic_output` is the underlying
"write a temporary file in the target's directory, then ``os.replace``" helper, also used by
the CLI for ``.npz`` files. :func:`final_cell_counts` is the histogram of panel (d), shared
with the CLI's summary.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .scenario import Scenario

__all__ = ["atomic_output", "final_cell_counts", "plot_drift", "save_figure"]

_KM = 1e-3
_MAX_POINTS = 60_000  # trajectory points drawn in panels (b) and (c); more adds only ink


# ---------------------------------------------------------------------------------------
# atomic output
# ---------------------------------------------------------------------------------------
def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it onto ``path`` atomically.

    The temporary file lives in the same directory (so ``os.replace`` is a rename on one
    file system) and keeps ``path``'s suffix (so writers that infer a format from it work).
    If the body raises, the temporary file is removed and ``path`` is left untouched. The
    result gets the usual permissions of a new file (0666 minus the umask).

    Raises:
        ValueError: if the directory of ``path`` does not exist.
    """
    target = Path(path)
    directory = target.parent
    if not directory.is_dir():
        raise ValueError(f"{os.fspath(target)}: directory {os.fspath(directory)!r} does not exist")
    fd, tmp_name = tempfile.mkstemp(
        dir=directory, prefix=f".{target.name}.", suffix=f".tmp{target.suffix}"
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 120) -> Path:
    """Save ``fig`` to ``path`` atomically; the format comes from the suffix (default PNG).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    target = Path(path)
    fmt = target.suffix[1:].lower() or "png"
    with atomic_output(target) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return target


# ---------------------------------------------------------------------------------------
# data helpers
# ---------------------------------------------------------------------------------------
def final_cell_counts(
    final_xy: NDArray[np.floating], scenario: Scenario
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Histogram of final horizontal positions on the scenario's search grid.

    Args:
        final_xy: ``(n, 2)`` final positions (x, y) in metres.
        scenario: gives ``grid_shape`` (nx, ny) and ``cell_size_m``.

    Returns:
        ``(counts, x_edges, y_edges)``: ``counts`` has shape ``(nx, ny)`` and is indexed
        ``[ix, iy]``; edges are in metres from the grid origin. Particles outside the grid
        are not counted (``counts.sum()`` tells how many are inside).
    """
    nx, ny = scenario.grid_shape
    g = scenario.cell_size_m
    x_edges = np.arange(nx + 1, dtype=np.float64) * g
    y_edges = np.arange(ny + 1, dtype=np.float64) * g
    xy = np.asarray(final_xy, dtype=np.float64).reshape(-1, 2)
    counts, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=(x_edges, y_edges))
    return counts.astype(np.int64), x_edges, y_edges


def _field(trajectories: Any, name: str) -> NDArray[Any]:
    try:
        return np.asarray(getattr(trajectories, name))
    except AttributeError:
        raise ValueError(f"trajectories has no field {name!r}") from None


def _checked(trajectories: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
    times = _field(trajectories, "times_s").astype(np.float64)
    pos = _field(trajectories, "positions").astype(np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"trajectories.positions has shape {pos.shape}; expected (T, n, 3)")
    if times.shape != (pos.shape[0],):
        raise ValueError(
            f"trajectories.times_s has shape {times.shape}; expected ({pos.shape[0]},)"
        )
    if pos.shape[0] == 0 or pos.shape[1] == 0:
        raise ValueError(f"trajectories are empty: positions shape {pos.shape}")
    resting = getattr(trajectories, "resting", None)
    return times, pos, resting


def _resting_mask(resting: Any, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if resting is None:
        return np.zeros(shape, dtype=bool)
    rest = np.asarray(resting, dtype=bool)
    if rest.shape != shape:
        raise ValueError(f"trajectories.resting has shape {rest.shape}; expected {shape}")
    return rest


def _padded(lo: float, hi: float, frac: float = 0.08, minimum: float = 0.05) -> tuple[float, float]:
    span = max(hi - lo, minimum)
    mid = 0.5 * (lo + hi)
    half = 0.5 * span * (1.0 + 2.0 * frac)
    return mid - half, mid + half


# ---------------------------------------------------------------------------------------
# the figure
# ---------------------------------------------------------------------------------------
def plot_drift(
    trajectories: Any,
    scenario: Scenario,
    path: str | os.PathLike[str] | None = None,
    max_tracks: int = 200,
    *,
    seed: int = 0,
) -> Figure:
    """Draw the drift figure (paper Figs 4-7) and optionally save it atomically.

    Args:
        trajectories: a drift result with ``times_s (T,)``, ``positions (T, n, 3)`` in metres
            and optionally ``resting (T, n)`` (true where a particle lies on the seabed).
        scenario: the scenario that produced it (name, grid, last known position, seabed).
        path: if given, the figure is written there with :func:`save_figure`.
        max_tracks: at most this many tracks (a random sample, drawn with ``seed``) in the
            3-D panel; panels (b)-(d) use every particle.
        seed: seed of that sample, so the same data give the same picture.

    Returns:
        The :class:`matplotlib.figure.Figure` (Agg canvas; no pyplot state).

    Raises:
        ValueError: on trajectories of the wrong shape or ``max_tracks < 1``.
    """
    from matplotlib.figure import Figure

    if int(max_tracks) < 1:
        raise ValueError(f"max_tracks={max_tracks!r} must be at least 1")
    times, pos, resting = _checked(trajectories)
    n_times, n, _ = pos.shape
    hours = float(times[-1] - times[0]) / 3600.0
    x0, y0, z0 = (float(c) for c in scenario.initial_position_m)
    km = pos * _KM
    rng = np.random.default_rng(seed)

    fig = Figure(figsize=(13.0, 10.5), layout="constrained")
    fig.suptitle(
        f"Monte Carlo drift: scenario '{scenario.name}', {n:,} particles, {hours:.4g} h",
        fontsize=13,
    )
    ax3d = fig.add_subplot(2, 2, 1, projection="3d")
    ax_xy = fig.add_subplot(2, 2, 2)
    ax_xz = fig.add_subplot(2, 2, 3)
    ax_d = fig.add_subplot(2, 2, 4)

    # ---- (a) 3-D cloud of a sample of tracks ------------------------------------------
    k = min(int(max_tracks), n)
    sample = np.sort(rng.choice(n, size=k, replace=False)) if k < n else np.arange(n)
    for j in sample:
        ax3d.plot(km[:, j, 0], km[:, j, 1], km[:, j, 2], lw=0.6, alpha=0.45, color="tab:blue")
    ax3d.scatter(
        km[-1, sample, 0],
        km[-1, sample, 1],
        km[-1, sample, 2],
        s=4,
        color="tab:red",
        depthshade=False,
        label="final positions",
    )
    ax3d.scatter(
        [x0 * _KM],
        [y0 * _KM],
        [z0 * _KM],
        marker="*",
        s=120,
        color="k",
        depthshade=False,
        label="last known position",
    )
    ax3d.set_xlabel("x east (km)")
    ax3d.set_ylabel("y north (km)")
    ax3d.set_zlabel("z (km)", labelpad=12)
    ax3d.set_title(f"(a) {k} of {n:,} trajectories, {hours:.4g} h")
    ax3d.legend(loc="upper left", fontsize=8)

    # ---- (b), (c): trajectory points, coloured by time -----------------------------------
    # a particle resting on the seabed repeats one point: keep only its first resting frame
    rest = _resting_mask(resting, pos.shape[:2])
    keep = np.ones((n_times, n), dtype=bool)
    keep[1:] = ~rest[:-1]
    t_hours = np.broadcast_to(((times - times[0]) / 3600.0)[:, None], (n_times, n))[keep]
    flat = km[keep]
    if flat.shape[0] > _MAX_POINTS:
        pick = rng.choice(flat.shape[0], size=_MAX_POINTS, replace=False)
        flat, t_pts = flat[pick], t_hours[pick]
    else:
        t_pts = t_hours
    # the sampled tracks of panel (a) as faint lines under the points, for continuity
    for j in sample:
        ax_xy.plot(km[:, j, 0], km[:, j, 1], lw=0.3, alpha=0.25, color="0.4", zorder=1)
        ax_xz.plot(km[:, j, 0], km[:, j, 2], lw=0.3, alpha=0.25, color="0.4", zorder=1)
    scat_kw = dict(
        c=t_pts,
        cmap="viridis",
        s=1.5,
        alpha=0.5,
        linewidths=0,
        rasterized=True,
        vmin=0.0,
        vmax=max(hours, 1e-9),
    )
    sc = ax_xy.scatter(flat[:, 0], flat[:, 1], **scat_kw)
    ax_xy.plot(
        x0 * _KM, y0 * _KM, marker="*", ms=13, color="k", ls="none", label="last known position"
    )
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("x east (km)")
    ax_xy.set_ylabel("y north (km)")
    ax_xy.set_title("(b) trajectory points, XOY projection")
    ax_xy.legend(loc="upper left", fontsize=8)
    ax_xy.grid(alpha=0.3)

    ax_xz.scatter(flat[:, 0], flat[:, 2], **scat_kw)
    ax_xz.plot(
        x0 * _KM, z0 * _KM, marker="*", ms=13, color="k", ls="none", label="last known position"
    )
    z_min, z_max = float(km[..., 2].min()), float(km[..., 2].max())
    seabed_km = -scenario.seabed_depth_m * _KM
    if z_min - seabed_km < max(0.05, 0.1 * (z_max - z_min)):  # the cloud reaches the seabed
        ax_xz.axhline(seabed_km, color="saddlebrown", lw=1.5, label="seabed")
        z_min = seabed_km
    ax_xz.set_ylim(*_padded(z_min, z_max))
    ax_xz.set_xlabel("x east (km)")
    ax_xz.set_ylabel("z (km, 0 = sea surface)")
    ax_xz.set_title("(c) trajectory points, XOZ projection")
    ax_xz.legend(loc="best", fontsize=8)
    ax_xz.grid(alpha=0.3)
    for ax in (ax_xy, ax_xz):
        fig.colorbar(sc, ax=ax, label="time since loss of contact (h)", shrink=0.9)

    # ---- (d) final-position distribution on the search grid ------------------------------
    final = pos[-1]
    counts, xe, ye = final_cell_counts(final[:, :2], scenario)
    prob = counts / n
    inside = int(counts.sum())
    masked = np.ma.masked_equal(prob.T, 0.0)  # pcolormesh wants [row = y, col = x]
    mesh = ax_d.pcolormesh(xe * _KM, ye * _KM, masked, cmap="magma_r", shading="flat")
    fig.colorbar(mesh, ax=ax_d, label="probability per cell", shrink=0.9)
    ax_d.plot(
        x0 * _KM,
        y0 * _KM,
        marker="*",
        ms=14,
        color="tab:cyan",
        mec="k",
        ls="none",
        label="last known position",
    )
    if inside:
        ix, iy = np.unravel_index(int(np.argmax(counts)), counts.shape)
        cx, cy = (xe[ix] + xe[ix + 1]) / 2, (ye[iy] + ye[iy + 1]) / 2
        ax_d.plot(
            cx * _KM,
            cy * _KM,
            marker="s",
            ms=9,
            mfc="none",
            mec="tab:green",
            mew=2,
            ls="none",
            label=f"densest cell ({np.hypot(cx - x0, cy - y0) * _KM:.2f} km)",
        )
    frac_rest = float(rest[-1].mean()) if resting is not None else float("nan")
    # zoom to the occupied cells (plus a margin of two cells), inside the grid
    g = scenario.cell_size_m
    occ_x = np.flatnonzero(counts.sum(axis=1))
    occ_y = np.flatnonzero(counts.sum(axis=0))
    if occ_x.size:
        lo_x = max(xe[0], min(xe[occ_x[0]], x0) - 2 * g)
        hi_x = min(xe[-1], max(xe[occ_x[-1] + 1], x0) + 2 * g)
        lo_y = max(ye[0], min(ye[occ_y[0]], y0) - 2 * g)
        hi_y = min(ye[-1], max(ye[occ_y[-1] + 1], y0) + 2 * g)
        ax_d.set_xlim(lo_x * _KM, hi_x * _KM)
        ax_d.set_ylim(lo_y * _KM, hi_y * _KM)
    ax_d.set_aspect("equal")
    ax_d.set_xlabel("x east (km)")
    ax_d.set_ylabel("y north (km)")
    rest_txt = "" if np.isnan(frac_rest) else f", {frac_rest:.0%} on seabed"
    ax_d.set_title(
        f"(d) final positions at {hours:.4g} h, {g:g} m cells\n"
        f"{inside / n:.1%} inside the grid{rest_txt}",
        fontsize=10,
    )
    ax_d.legend(loc="upper left", fontsize=8)

    if path is not None:
        save_figure(fig, path)
    return fig
