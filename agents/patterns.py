"""IAMSAR search patterns (IAMSAR Manual Vol. II, ch. 5) on the search grid.

Each pattern is a *track*: a sequence of cells, each 8-adjacent to the next, drawn on the grid
from the datum. The sonar goes to the track's first cell (``move`` mode by a shortest path,
sweeping what it passes; ``cell`` mode directly) and then follows it cell by cell: ``move``
mode with one move per cell, ``cell`` mode by naming the next cell. Track cells off the grid
are dropped (the sonar walks along the edge to the next cell of the track that is on it), so a
pattern never leaves the grid.

* Datum: the cell of maximum belief in the first observation (lowest label on ties).
* Track spacing S (cells): the sensor's catalog sweep width W at coverage C = W / S = 1,
  rounded down to whole cells, at least 1 (:meth:`EnvSpec.spacing_cells`); with K sonars the
  smallest of theirs. ``spacing=`` overrides it.
* When a track is finished before the horizon, the pattern is drawn again from the datum of
  the current belief (its maximum), sized for the steps that remain: the next search.

Patterns:

``sweep`` (parallel track, PS): a rectangle about the datum, as large as the team can cover in
the remaining steps at coverage 1 (IAMSAR's effort-limited area: area = K x S x steps cells,
less the transit to its corner), its sides in the ratio of the belief's spread in x and y
(``area=(width, height)`` overrides it). Tracks run parallel to the longer side, S apart, the
first S // 2 cells in from the edge (the last closer to its neighbour if the width is not a
multiple of S), joined at the ends (boustrophedon); the start is the
corner nearest the sonar. K sonars split the rectangle into K adjacent strips across the
tracks, one each (assigned by least transit).

``expanding-square`` (SS): from the datum, legs of S, S, 2S, 2S, 3S, 3S, ... cells, turning
90 degrees right after each, the first leg north. K sonars share one square: its rings (half
sides S, 2S, ...) are cut into K arcs of equal bearing, and each sonar sweeps its arc of each
ring, stepping out ring by ring (``team="arcs"``); ``team="turned"`` gives each sonar its own
square instead, turned by 90 k degrees (k = 0..3) and mirrored for k = 4..7 (IAMSAR's
coordinated turned patterns: they overlap).

``sector`` (VS): three equilateral triangles with a vertex at the datum: out R along the
heading, turn 120 degrees right, R across, turn 120 degrees right, back through the datum and
R beyond, and so on (nine legs of R, the datum crossed after every third). The next pattern is
turned 30 degrees right (IAMSAR's second sector search), then 60 and 90 degrees, then the radius
grows by S. The first heading is north; sonar k of K turns its patterns by a further 120 k / K
degrees (K = 2: the two patterns fill a hexagon). Radius R (cells): ``radius=`` or
max(2 S, round(n / 18)) for a horizon of n steps, so that two patterns fill the horizon.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from .base import EnvSpec, SearchPolicy, TeamView

__all__ = [
    "ExpandingSquarePolicy",
    "PatternPolicy",
    "SectorPolicy",
    "SweepPolicy",
    "expanding_square_arcs",
    "expanding_square_track",
    "raster_line",
    "sector_track",
    "sweep_track",
]


# ---------------------------------------------------------------------------- geometry
def raster_line(a: tuple[float, float], b: tuple[float, float]) -> list[tuple[int, int]]:
    """The cells of the straight track from point ``a`` to point ``b`` (cell units), ``a``'s
    cell excluded; consecutive cells are 8-adjacent (one Chebyshev step)."""
    ax, ay = a
    bx, by = b
    n = int(math.ceil(max(abs(bx - ax), abs(by - ay)) - 1e-9))
    out: list[tuple[int, int]] = []
    last = (math.floor(ax + 0.5), math.floor(ay + 0.5))
    for i in range(1, n + 1):
        t = i / n
        c = (math.floor(ax + (bx - ax) * t + 0.5), math.floor(ay + (by - ay) * t + 0.5))
        if c != last:
            out.append(c)
            last = c
    return out


def sweep_track(
    x0: int, y0: int, width: int, height: int, spacing: int, along_x: bool,
    flip_u: bool = False, flip_v: bool = False,
) -> list[tuple[int, int]]:
    """Parallel-track (boustrophedon) track of the rectangle of ``width`` x ``height`` cells
    with south-west cell (x0, y0): tracks along x (``along_x``) or y, ``spacing`` apart, the
    first ``spacing // 2`` in from the edge (the last moved in so that no cell is more than
    half a spacing from a track), joined at their ends. ``flip_u``/``flip_v`` start
    at the far end of the first track / the far side (to begin in another corner)."""
    Lu, Lv = (width, height) if along_x else (height, width)
    vs = list(range(spacing // 2, Lv, spacing)) or [(Lv - 1) // 2]
    if (Lv - 1) - vs[-1] > spacing // 2:  # the far edge beyond half a spacing: one more track
        vs.append(Lv - 1 - spacing // 2)
    uv: list[tuple[int, int]] = []
    for j, v in enumerate(vs):
        us = range(Lu) if j % 2 == 0 else range(Lu - 1, -1, -1)
        if j > 0:  # cross over from the previous track's end
            u_end = uv[-1][0]
            uv.extend((u_end, w) for w in range(vs[j - 1] + 1, v))
        uv.extend((u, v) for u in us)
    out = []
    for u, v in uv:
        if flip_u:
            u = Lu - 1 - u
        if flip_v:
            v = Lv - 1 - v
        out.append((x0 + u, y0 + v) if along_x else (x0 + v, y0 + u))
    return out


_COMPASS = [(0, 1), (1, 0), (0, -1), (-1, 0)]  # N, E, S, W: turning right


def expanding_square_track(
    datum: tuple[int, int], spacing: int, extent: int, rotation: int = 0, mirror: bool = False
) -> list[tuple[int, int]]:
    """Expanding-square track from ``datum``: legs of S, S, 2S, 2S, ... turning right (left
    if ``mirror``), the first leg north turned right by 90 x ``rotation`` degrees; until the
    square's half-side exceeds ``extent`` cells."""
    x, y = datum
    out = [(x, y)]
    n = 1
    while True:
        length = ((n + 1) // 2) * spacing
        i = (rotation + (n - 1) * (-1 if mirror else 1)) % 4
        dx, dy = _COMPASS[i]
        for _ in range(length):
            x, y = x + dx, y + dy
            out.append((x, y))
        if length > 2 * extent and n % 2 == 0:  # legs of L cover a square of half-side L / 2
            return out
        n += 1


def expanding_square_arcs(
    datum: tuple[int, int], spacing: int, extent: int, n_sonars: int
) -> list[list[tuple[int, int]]]:
    """The expanding square shared by K sonars: the square rings of half-side S, 2S, 3S, ...
    about ``datum``, each cut into K arcs of equal bearing (sonar k: bearings 360 k / K to
    360 (k + 1) / K from north); sonar k sweeps its arc of each ring in turn, clockwise on
    odd rings and anticlockwise on even ones, so that it steps straight out to the next ring
    at an edge of its arc. Sonar 0 starts at the datum. Together the K tracks sweep every
    ring once, as one square would, K times as fast."""
    dx0, dy0 = datum
    K = n_sonars
    tracks: list[list[tuple[int, int]]] = [[(dx0, dy0)] if k == 0 else [] for k in range(K)]
    j = 1
    while True:
        m = j * spacing
        ring = [(x, y) for x in range(-m, m + 1) for y in range(-m, m + 1)
                if max(abs(x), abs(y)) == m]
        bearing = {c: math.degrees(math.atan2(c[0], c[1])) % 360.0 for c in ring}
        ring.sort(key=bearing.__getitem__)
        for k in range(K):
            lo, hi = 360.0 * k / K, 360.0 * (k + 1) / K
            arc = [(dx0 + x, dy0 + y) for x, y in ring if lo <= bearing[(x, y)] < hi]
            if j % 2 == 0:
                arc.reverse()
            if not arc:
                continue
            if tracks[k]:  # step out from the last ring to this one
                tracks[k].extend(raster_line(tracks[k][-1], arc[0])[:-1])
            tracks[k].extend(arc)
        if m > extent:
            return tracks
        j += 1


def sector_track(
    datum: tuple[int, int], radius: float, heading_deg: float
) -> list[tuple[int, int]]:
    """One sector-search (VS) pattern: three equilateral triangles of side ``radius`` with a
    vertex at ``datum``, first leg along ``heading_deg`` (compass, clockwise from north),
    turning 120 degrees right after each leg; returns to the datum at the end."""
    dx, dy = float(datum[0]), float(datum[1])

    def unit(compass: float) -> tuple[float, float]:
        a = math.radians(90.0 - compass)
        return math.cos(a), math.sin(a)

    h = heading_deg
    verts = [(dx, dy)]
    for turn in (0.0, 240.0, 120.0):  # each triangle's first leg continues the last one
        u1 = unit(h + turn)
        u2 = unit(h + turn + 120.0)
        p1 = (dx + radius * u1[0], dy + radius * u1[1])
        p2 = (p1[0] + radius * u2[0], p1[1] + radius * u2[1])
        verts += [p1, p2, (dx, dy)]
    out = [datum]
    for a, b in zip(verts[:-1], verts[1:], strict=True):
        out.extend(raster_line(a, b))
    return out


# ---------------------------------------------------------------------------- policies
class PatternPolicy(SearchPolicy):
    """Follows one track per sonar (module docstring); subclasses draw the tracks."""

    def __init__(self, spec: EnvSpec, spacing: int | None = None) -> None:
        super().__init__(spec)
        if spacing is not None and (isinstance(spacing, bool) or int(spacing) != spacing
                                    or spacing < 1):
            raise ValueError(f"spacing={spacing!r}: expected an integer number of cells >= 1")
        self.spacing = (
            int(spacing) if spacing is not None
            else min(spec.spacing_cells(k) for k in range(spec.n_sonars))
        )
        self._start_episode()

    def _start_episode(self, seed: int | None = None) -> None:
        self.tracks: list[np.ndarray] | None = None  # per sonar: on-grid labels
        self._idx: list[int] = []
        self.n_plans = 0
        self._started = False  # at the first decision no cell is swept yet

    # ------------------------------------------------------------------ drawing
    def draw(self, view: TeamView) -> list[list[tuple[int, int]]]:
        """One track (cells, possibly off the grid) per sonar."""
        raise NotImplementedError

    def datum(self, view: TeamView) -> tuple[int, int]:
        return self.spec.xy(int(np.argmax(view.belief)))

    def _replan(self, view: TeamView) -> None:
        spec = self.spec
        tracks = []
        for cells in self.draw(view):
            arr = np.array(cells, dtype=np.int64).reshape(-1, 2)
            keep = spec.on_grid(arr[:, 0], arr[:, 1])
            tracks.append(arr[keep, 0] + spec.nx * arr[keep, 1])
        self.tracks = tracks
        self._idx = [0] * len(tracks)
        self.n_plans += 1

    # ------------------------------------------------------------------ following
    def _next(self, k: int, here: int) -> int | None:
        """Sonar k's next track cell (advancing past reached cells), None when done."""
        track, i = self.tracks[k], self._idx[k]
        if self.spec.action_mode == "move":
            while i < len(track) and track[i] == here and (self._started or i > 0):
                i += 1
            self._idx[k] = i
        return int(track[i]) if i < len(track) else None

    def plan(self, view: TeamView) -> np.ndarray:
        K = len(view.cells)
        for _attempt in range(2):
            if self.tracks is None or len(self.tracks) != K:
                self._replan(view)
            goals = [self._next(k, int(view.cells[k])) for k in range(K)]
            if all(g is not None for g in goals):
                break
            self.tracks = None  # a track is finished: draw the pattern again
        out = np.empty(K, dtype=np.int64)
        for k in range(K):
            here = int(view.cells[k])
            goal = goals[k] if goals[k] is not None else here
            out[k] = self.to_action(k, here, goal)
            if self.spec.action_mode == "cell" and goals[k] is not None:
                self._idx[k] += 1
        self._started = True
        return out


class SweepPolicy(PatternPolicy):
    """IAMSAR parallel-track sweep of the effort-limited area about the datum (module
    docstring). Args: ``spacing`` (cells), ``area`` ((width, height) in cells)."""

    def __init__(
        self, spec: EnvSpec, spacing: int | None = None, area: tuple[int, int] | None = None
    ) -> None:
        super().__init__(spec, spacing)
        if area is not None:
            w, h = (int(v) for v in area)
            if w < 1 or h < 1:
                raise ValueError(f"area={area!r}: expected (width, height) >= 1 cell")
            area = (w, h)
        self.area = area

    def rectangle(self, view: TeamView) -> tuple[int, int, int, int]:
        """(x0, y0, width, height) of the area to sweep."""
        spec, S, K = self.spec, self.spacing, len(view.cells)
        dx, dy = self.datum(view)
        if self.area is not None:
            w, h = self.area
        else:
            p = view.belief / max(view.belief.sum(), 1e-300)
            mx, my = p @ spec.cell_ix, p @ spec.cell_iy
            sx = math.sqrt(max(p @ (spec.cell_ix - mx) ** 2, 0.25))
            sy = math.sqrt(max(p @ (spec.cell_iy - my) ** 2, 0.25))
            ratio = min(max(sx / sy, 0.25), 4.0)
            steps = max(self.remaining_steps(view), 1.0)
            area = K * S * steps
            for _ in range(5):  # leave time for the transit to the corner
                area = K * S * max(steps - 0.5 * math.sqrt(area), 1.0)
            w = max(1, round(math.sqrt(area * ratio)))
            h = max(1, round(area / w))
        w, h = min(w, spec.nx), min(h, spec.ny)
        x0 = min(max(dx - (w - 1) // 2, 0), spec.nx - w)
        y0 = min(max(dy - (h - 1) // 2, 0), spec.ny - h)
        return x0, y0, w, h

    def draw(self, view: TeamView) -> list[list[tuple[int, int]]]:
        spec, S, K = self.spec, self.spacing, len(view.cells)
        x0, y0, w, h = self.rectangle(view)
        along_x = w >= h
        Lv = h if along_x else w
        # K strips across the tracks (as equal as whole cells allow).
        edges = [round(j * Lv / K) for j in range(K + 1)]
        strips = [(edges[j], edges[j + 1] - edges[j]) for j in range(K) if edges[j + 1] > edges[j]]
        options = []  # per strip: the four corner starts
        for v0, lv in strips:
            sx0, sy0 = (x0, y0 + v0) if along_x else (x0 + v0, y0)
            sw, sh = (w, lv) if along_x else (lv, h)
            options.append(
                [sweep_track(sx0, sy0, sw, sh, S, along_x, fu, fv)
                 for fu in (False, True) for fv in (False, True)]
            )
        here = [spec.xy(int(c)) for c in view.cells]

        def dist(a, b):
            return max(abs(a[0] - b[0]), abs(a[1] - b[1]))

        cost = np.array(
            [[min(dist(hk, t[0]) for t in opts) for opts in options] for hk in here], float
        )
        rows, cols = linear_sum_assignment(cost)
        tracks: list[list[tuple[int, int]]] = [[hk] for hk in here]  # no strip: stay
        for k, j in zip(rows, cols, strict=True):
            tracks[k] = min(options[j], key=lambda t, hk=here[k]: dist(hk, t[0]))
        return tracks


class ExpandingSquarePolicy(PatternPolicy):
    """IAMSAR expanding square from the datum (module docstring). Args: ``spacing``;
    ``team`` for K > 1 sonars: ``"arcs"`` (default; the rings of one square shared out in
    arcs, :func:`expanding_square_arcs`) or ``"turned"`` (each sonar its own square, turned
    by 90 k degrees: IAMSAR's turned patterns, which overlap)."""

    def __init__(self, spec: EnvSpec, spacing: int | None = None, team: str = "arcs") -> None:
        super().__init__(spec, spacing)
        if team not in ("arcs", "turned"):
            raise ValueError(f"team={team!r} is not one of ['arcs', 'turned']")
        self.team = team

    def draw(self, view: TeamView) -> list[list[tuple[int, int]]]:
        spec = self.spec
        dx, dy = self.datum(view)
        extent = max(dx, spec.nx - 1 - dx, dy, spec.ny - 1 - dy) + self.spacing
        if len(view.cells) > 1 and self.team == "arcs":
            return expanding_square_arcs((dx, dy), self.spacing, extent, len(view.cells))
        return [
            expanding_square_track(
                (dx, dy), self.spacing, extent, rotation=k % 4, mirror=(k // 4) % 2 == 1
            )
            for k in range(len(view.cells))
        ]


class SectorPolicy(PatternPolicy):
    """IAMSAR sector search about the datum (module docstring). Args: ``radius`` (cells),
    ``spacing``; ``heading_deg`` of the first leg (default 0, north)."""

    def __init__(
        self,
        spec: EnvSpec,
        radius: float | None = None,
        spacing: int | None = None,
        heading_deg: float = 0.0,
    ) -> None:
        super().__init__(spec, spacing)
        if radius is not None and not (math.isfinite(radius) and radius >= 1):
            raise ValueError(f"radius={radius!r}: expected a number of cells >= 1")
        self.radius = (
            float(radius) if radius is not None
            else float(max(2 * self.spacing, round(spec.horizon_steps / 18)))
        )
        self.heading_deg = float(heading_deg)

    def draw(self, view: TeamView) -> list[list[tuple[int, int]]]:
        j = self.n_plans  # patterns drawn so far this episode
        K = len(view.cells)
        radius = self.radius + self.spacing * (j // 4)
        datum = self.datum(view)
        return [
            sector_track(datum, radius, self.heading_deg + 30.0 * (j % 4) + 120.0 * k / K)
            for k in range(K)
        ]
