"""Frames of the search: belief heat map, searched cells, sonar tracks and the true target."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

CELL_PX = 12
SONAR_COLOURS = np.array(
    [[230, 57, 70], [255, 183, 3], [42, 157, 143], [131, 56, 236]], dtype=np.uint8
)


@lru_cache(maxsize=1)
def _colormap() -> np.ndarray:
    from matplotlib import colormaps

    return (colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def render_frame(core, b: int) -> np.ndarray:
    """(ny * CELL_PX, nx * CELL_PX, 3) uint8 image of environment ``b``; north is up.

    Belief: viridis, scaled to its maximum. Searched cells: dimmed. Sonar: a coloured frame
    around its cell, with its track dotted. True target: a white cross (evaluation view).
    """
    nx, ny, px = core.nx, core.ny, CELL_PX
    belief = core.belief[b].reshape(ny, nx)
    top = belief.max()
    level = (belief / top * 255).astype(np.uint8) if top > 0 else np.zeros_like(belief, np.uint8)
    cells = _colormap()[level].astype(np.float32)  # (ny, nx, 3)
    steps = int(min(core.steps[b], core.track.shape[1] - 1))
    searched = np.zeros(nx * ny, dtype=bool)
    searched[core.track[b, 1 : steps + 1].ravel()] = True
    cells[searched.reshape(ny, nx)] *= 0.55
    img = np.repeat(np.repeat(cells.astype(np.uint8), px, axis=0), px, axis=1)
    for k in range(core.n_sonars):
        colour = SONAR_COLOURS[k % len(SONAR_COLOURS)]
        for cell in core.track[b, : steps + 1, k]:
            iy, ix = divmod(int(cell), nx)
            c = px // 2
            img[iy * px + c - 1 : iy * px + c + 1, ix * px + c - 1 : ix * px + c + 1] = colour
        iy, ix = divmod(int(core.sonar_cell[b, k]), nx)
        y0, x0 = iy * px, ix * px
        img[y0 : y0 + 2, x0 : x0 + px] = colour
        img[y0 + px - 2 : y0 + px, x0 : x0 + px] = colour
        img[y0 : y0 + px, x0 : x0 + 2] = colour
        img[y0 : y0 + px, x0 + px - 2 : x0 + px] = colour
    for t, cell in enumerate(core.target_cell[b]):
        if cell < 0:
            continue
        iy, ix = divmod(int(cell), nx)
        d = np.arange(2, px - 2)
        colour = (255, 80, 80) if core.found[b, t] else (255, 255, 255)
        img[iy * px + d, ix * px + d] = colour
        img[iy * px + d, ix * px + px - 1 - d] = colour
    return np.ascontiguousarray(img[::-1])  # row 0 of the grid is the south edge


def render_env(core, render_mode: str | None, fps: float) -> np.ndarray | None:
    """``Env.render`` of a batch-of-one face: the frame (``"rgb_array"``), or shown in a
    window (``"human"``, returns None); warns and returns None without a render mode."""
    if render_mode is None:
        import gymnasium

        gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
        return None
    frame = render_frame(core, 0)
    if render_mode == "human":
        show_frame(frame, fps)
        return None
    return frame


def show_frame(frame: np.ndarray, fps: float) -> None:
    """Show a frame in a matplotlib window (``render_mode="human"``)."""
    import matplotlib.pyplot as plt

    fig = plt.figure("subsearch-env")
    if not fig.axes:
        ax = fig.add_subplot()
        ax.set_axis_off()
        ax.imshow(frame)
    else:
        fig.axes[0].images[0].set_data(frame)
    plt.pause(1.0 / fps)
