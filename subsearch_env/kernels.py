"""Compiled per-step kernels of the search core (numba).

A search step touches every cell of every environment a few times; as numpy calls that is
dozens of passes and dozens of microseconds of call overhead per step. These kernels fuse
the belief work of one step into one or two passes. They compute exactly what the numpy
functions of :mod:`subsearch_env.belief` compute (eq 4 prior, Bayes update of the looks,
particle histogram and reweighting); the tests check them against those functions.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True)
def poisson_step(  # pragma: no cover
    pmf, pmf_index, centres, centre_index, inv_counts, ring_of, renormalise, relax, survival,
    dest, factor, belief_out, obs_out, outside_out,
):
    """The ring prior (eq 4, or its ensemble form) times the survival map, then this step's
    looks (Bayes), per environment.

    Args:
        pmf: (P, R, n_k) ring pmf rows (any positive scale when ``renormalise``), P = 1
            (shared) or B; env b uses row ``min(pmf_index[b], R - 1)`` of its table.
        centres: (B, S, 2) int64 centre cells (ix, iy); env b uses
            ``centres[b, min(centre_index[b], S - 1)]``.
        inv_counts: (ny, nx, n_k) 1 / N_k for every centre (0 where N_k = 0): the cells of
            ring k inside the grid (eq 4), or of the whole ring (its part off the grid is
            then the mass outside the grid).
        ring_of: (ny, nx) int64 ring k of the offset (|dy|, |dx|) from the centre:
            ``dy + dx`` for the paper's Manhattan rings.
        renormalise: divide each pmf row by its sum over the rings that have cells
            (eq 4: the mass of rings that do not fit is dropped); otherwise the rows are
            probabilities as they are.
        relax: (P2, R2) float64 (P2 = 1 or B, indexed as ``pmf``): the share of each
            cell's record of past looks, 1 - survival, kept when the step begins (1: all
            of it, the paper's stationary target; less: the target may have moved in).
        survival: (B, C) float64 product of (1 - q) over past looks; updated in place.
        dest: (B, K) int64 cells looked at this step.
        factor: (B, K) float64 (1 - q) of each look (1: no look).
        belief_out: (B, C) float64, receives the posterior probability of each cell after
            the looks (summing to 1 - outside).
        obs_out: (B, C) float32, receives it too (the observation's dtype).
        outside_out: (B,) float64, receives the posterior probability that the target is
            off the grid (the prior's mass outside, never searched).

    Returns:
        (B,) float64 probability, under the predicted belief, that this step's looks detect
        the target (belief mass swept times q, repeated looks compounding).
    """
    n_env = survival.shape[0]
    swept = np.zeros(n_env)
    w = np.empty(inv_counts.shape[2])
    for b in range(n_env):
        swept[b] = _poisson_env(b, pmf, pmf_index, centres, centre_index, inv_counts,
                                ring_of, renormalise, relax, survival, dest, factor, belief_out,
                                obs_out, outside_out, w)
    return swept


@njit(cache=True, nogil=True, parallel=True)
def poisson_step_threads(  # pragma: no cover
    pmf, pmf_index, centres, centre_index, inv_counts, ring_of, renormalise, relax, survival,
    dest, factor, belief_out, obs_out, outside_out,
):
    """:func:`poisson_step` with the environments shared among the cores (for batches)."""
    n_env = survival.shape[0]
    swept = np.zeros(n_env)
    for b in prange(n_env):
        w = np.empty(inv_counts.shape[2])
        swept[b] = _poisson_env(b, pmf, pmf_index, centres, centre_index, inv_counts,
                                ring_of, renormalise, relax, survival, dest, factor, belief_out,
                                obs_out, outside_out, w)
    return swept


@njit(cache=True, nogil=True)
def _poisson_env(  # pragma: no cover
    b, pmf, pmf_index, centres, centre_index, inv_counts, ring_of, renormalise, relax,
    survival, dest, factor, belief_out, obs_out, outside_out, w,
):
    """Environment b of :func:`poisson_step` (``w``: a scratch row of n_k)."""
    n_cells = survival.shape[1]
    ny, nx, n_k = inv_counts.shape
    bi = np.int64(b)  # (a prange index is unsigned: mixed with signed ints it turns float)
    table = pmf[min(bi, pmf.shape[0] - 1)]  # (one table for all, or one per env)
    row = table[min(pmf_index[b], table.shape[0] - 1)]
    keep_row = relax[min(bi, relax.shape[0] - 1)]
    keep = keep_row[min(pmf_index[b], keep_row.shape[0] - 1)]
    centre = centres[b, min(centre_index[b], centres.shape[1] - 1)]
    cx, cy = centre[0], centre[1]
    inv = inv_counts[cy, cx]
    # ring k: pmf(k) / N_k per cell (eq 4: renormalised over the rings on the grid)
    norm = 1.0
    if renormalise:
        norm = 0.0
        for k in range(n_k):
            if inv[k] > 0.0:
                norm += row[k]
    for k in range(n_k):
        w[k] = row[k] * inv[k] / norm
    out = belief_out[b]
    s_b = survival[b]
    on_grid = 0.0  # the prior's mass on the grid
    total = 0.0  # unnormalised prior x survival, written straight into the output row
    for iy in range(ny):
        rings = ring_of[abs(iy - cy)]
        base = iy * nx
        for ix in range(nx):
            p = w[rings[abs(ix - cx)]]
            s = s_b[base + ix]
            if keep != 1.0:
                s = 1.0 - (1.0 - s) * keep
                s_b[base + ix] = s
            on_grid += p
            u = p * s
            out[base + ix] = u
            total += u
    outside = max(1.0 - on_grid, 0.0) if not renormalise else 0.0
    if not total > 0.0 and not outside > 0.0:
        # every cell with prior mass was searched with q = 1: the prior
        for iy in range(ny):
            for ix in range(nx):
                out[iy * nx + ix] = w[ring_of[abs(iy - cy), abs(ix - cx)]]
        total = on_grid
    total += outside
    removed = _apply_looks(out, s_b, dest[b], factor[b])  # unnormalised mass removed
    swept = removed / total
    left = total - removed
    if left > 0.0:
        scale = 1.0 / left
        for c in range(n_cells):
            out[c] *= scale
        outside_out[b] = outside * scale
    else:  # the looks covered all the mass: show the prior
        for iy in range(ny):
            for ix in range(nx):
                out[iy * nx + ix] = w[ring_of[abs(iy - cy), abs(ix - cx)]]
        outside_out[b] = outside
    out32 = obs_out[b]
    for c in range(n_cells):
        out32[c] = out[c]
    return swept


@njit(cache=True, nogil=True)
def poisson_reset(  # pragma: no cover
    envs, pmf, pmf_index, centres, centre_index, inv_counts, ring_of, renormalise, relax,
    survival, dest, factor, belief_out, obs_out, outside_out,
):
    """The first belief of the environments ``envs``: survival 1 (no look yet) and the
    ring prior (:func:`poisson_step`'s per-environment body with ``factor`` all ones)."""
    w = np.empty(inv_counts.shape[2])
    for b in envs:
        survival[b, :] = 1.0
        _poisson_env(b, pmf, pmf_index, centres, centre_index, inv_counts, ring_of,
                     renormalise, relax, survival, dest, factor, belief_out, obs_out,
                     outside_out, w)


@njit(cache=True, nogil=True)
def _apply_looks(belief, survival, cells, factor):  # pragma: no cover
    """Multiply each looked-at cell of ``belief`` and ``survival`` by the product of its
    looks' factors (two looks at one cell: (1 - q)^2); return the belief mass removed."""
    removed = 0.0
    for j in range(cells.shape[0]):
        c = cells[j]
        repeat = False
        for i in range(j):
            if cells[i] == c:
                repeat = True
                break
        if repeat:
            continue
        prod = 1.0
        for i in range(j, cells.shape[0]):
            if cells[i] == c:
                prod *= factor[i]
        removed += belief[c] * (1.0 - prod)
        belief[c] *= prod
        survival[c] *= prod
    return removed


@njit(cache=True, nogil=True)
def _label(x, y, cell_size, nx, ny):  # pragma: no cover
    """Eq 1 label as ``Grid.label``: the far edges belong to the last column/row; -1 off."""
    if not (x >= 0.0 and y >= 0.0 and x <= nx * cell_size and y <= ny * cell_size):
        return -1
    ix = min(int(np.floor(x / cell_size)), nx - 1)
    iy = min(int(np.floor(y / cell_size)), ny - 1)
    return iy * nx + ix


@njit(cache=True, nogil=True)
def cell_sums(pos, w, cell_size, nx, ny):  # pragma: no cover
    """(B, nx * ny + 1): the weights ``w`` (B, n) of the points ``pos`` (B, n, d >= 2, in m)
    summed per cell label (:func:`_label`), the last column off the grid. Each sum runs in
    point order, as ``np.bincount`` adds its weights: the same sums to the bit."""
    B, n = w.shape
    C = nx * ny
    out = np.zeros((B, C + 1))
    for b in range(B):
        for j in range(n):
            c = _label(pos[b, j, 0], pos[b, j, 1], cell_size, nx, ny)
            out[b, C if c < 0 else c] += w[b, j]
    return out


@njit(cache=True, nogil=True)
def reset_state(envs, starts, st, ep):  # pragma: no cover
    """The state ``st`` (:class:`~subsearch_env.types.SearchState`) of new episodes of
    ``envs`` at t0: every sonar in the cell of its episode's start ``starts[i]`` (clipped to
    the grid, as ``Grid.nearest_cell``), clock t0, no step, look, cost or detection yet, the
    targets in their cells at t0 (trajectory sample 1 of ``ep.targets_xy``)."""
    cell_size, nx, ny = ep.cell_size, ep.nx, ep.ny
    for i in range(envs.shape[0]):
        b = envs[i]
        ix = min(max(np.floor(starts[i, 0] / cell_size), 0.0), nx - 1.0)
        iy = min(max(np.floor(starts[i, 1] / cell_size), 0.0), ny - 1.0)
        cell = int(ix) + nx * int(iy)
        st.sonar_cell[b, :] = cell
        st.track[b, :, :] = cell
        st.off_grid[b, :] = False
        st.cost[b, :] = 0.0
        st.clock[b] = ep.t0
        st.steps[b] = 0
        st.n_found[b] = 0
        st.elapsed[b, 0] = 0.0
        st.prob_success[b] = 0.0
        for j in range(st.found.shape[1]):
            st.found[b, j] = False
            st.target_cell[b, j] = _label(ep.targets_xy[b, j, 1, 0], ep.targets_xy[b, j, 1, 1],
                                          cell_size, nx, ny)


@njit(cache=True, nogil=True)
def particle_step(  # pragma: no cover
    pos, weights, targets, dest, factor, cell_size, nx, ny, belief_out, obs_out, outside_out
):
    """Reweight particle filters by this step's looks and histogram them onto the grid.

    Args:
        pos: (R * P, 3) C-contiguous particle positions (x, y, z), filter r owning rows
            r * P .. r * P + P - 1 (2-D, so the label pass vectorises).
        weights: (R, P) normalised weights, updated in place (times (1 - q) per look at the
            particle's cell, renormalised; a filter left with no weight keeps zeros).
        targets: number of filters per environment (filter r belongs to env r // targets).
        dest, factor: (B, K) looked-at cells and their (1 - q).
        belief_out: (R, C) float64, the reweighted histogram: the probability of each cell
            (summing to 1 - outside; uniform when no weight is left, a depleted filter).
        obs_out: (R, C) float32, receives it too.
        outside_out: (R,) float64, receives the weight off the grid.

    Returns:
        swept (R,): the probability that this step's looks detected the target (the weight,
        on and off the grid, removed by the looks); ess (R,): 1 / sum(w^2) after the update.
    """
    n_rows, n_part = weights.shape
    swept = np.zeros(n_rows)
    ess = np.zeros(n_rows)
    scratch = np.empty((2, n_part))
    for r in range(n_rows):
        swept[r], ess[r] = _particle_row(r, pos, weights, targets, dest, factor, cell_size,
                                         nx, ny, belief_out, obs_out, outside_out, scratch)
    return swept, ess


@njit(cache=True, nogil=True, parallel=True)
def particle_step_threads(  # pragma: no cover
    pos, weights, targets, dest, factor, cell_size, nx, ny, belief_out, obs_out, outside_out
):
    """:func:`particle_step` with the filters shared among the cores (for batches)."""
    n_rows, n_part = weights.shape
    swept = np.zeros(n_rows)
    ess = np.zeros(n_rows)
    for r in prange(n_rows):
        scratch = np.empty((2, n_part))
        swept[r], ess[r] = _particle_row(r, pos, weights, targets, dest, factor, cell_size,
                                         nx, ny, belief_out, obs_out, outside_out, scratch)
    return swept, ess


@njit(cache=True, nogil=True)
def particle_reset(  # pragma: no cover
    envs, pos, weights, targets, dest, factor, cell_size, nx, ny, belief_out, obs_out,
    outside_out,
):
    """The first belief of the fresh clouds of ``envs``: equal weights and their
    histograms (:func:`particle_step`'s per-filter body with ``factor`` all ones)."""
    n_part = weights.shape[1]
    scratch = np.empty((2, n_part))
    for b in envs:
        for r in range(b * targets, (b + 1) * targets):
            weights[r, :] = 1.0 / n_part
            _particle_row(r, pos, weights, targets, dest, factor, cell_size, nx, ny,
                          belief_out, obs_out, outside_out, scratch)


@njit(cache=True, nogil=True)
def _particle_row(  # pragma: no cover
    r, pos, weights, targets, dest, factor, cell_size, nx, ny, belief_out, obs_out,
    outside_out, scratch
):
    """Filter r of :func:`particle_step`: (swept, ess). ``scratch``: (2, n) float64.

    Written as passes LLVM vectorises (look factors, weights), the labels pass without
    branches, and one scatter (the histogram)."""
    n_part = weights.shape[1]
    n_cells = nx * ny
    b = r // targets
    base = r * n_part
    labels, fac = scratch[0], scratch[1]  # labels as floats: -1 off the grid
    width, height = nx * cell_size, ny * cell_size
    for p in range(n_part):  # eq 1 labels, as _label, without branches
        # (2-D indexing: LLVM reads the (x, y, z) triples one by one; flat indices made it
        # gather them, 2x slower on this machine's CPUs)
        xv, yv = pos[base + p, 0], pos[base + p, 1]
        inside = (xv >= 0.0) & (yv >= 0.0) & (xv <= width) & (yv <= height)
        ix = min(np.floor(xv / cell_size), nx - 1.0)
        iy = min(np.floor(yv / cell_size), ny - 1.0)
        labels[p] = ix + nx * iy if inside else -1.0
        fac[p] = 1.0
    for j in range(dest.shape[1]):  # each look multiplies its cell's particles by 1 - q
        cell, f = float(dest[b, j]), factor[b, j]
        if f != 1.0:
            for p in range(n_part):
                fac[p] *= f if labels[p] == cell else 1.0
    w_row = weights[r]
    total = 0.0
    swept = 0.0
    for p in range(n_part):
        w = w_row[p]
        swept += w * (1.0 - fac[p])
        w *= fac[p]
        w_row[p] = w
        total += w
    out, out32 = belief_out[r], obs_out[r]
    if total <= 0.0:  # no weight left: a uniform belief, ESS 0
        for c in range(n_cells):
            out[c] = 1.0 / n_cells
            out32[c] = 1.0 / n_cells
        outside_out[r] = 0.0
        return swept, 0.0
    inv_total = 1.0 / total
    sq = 0.0
    for p in range(n_part):
        w = w_row[p] * inv_total
        w_row[p] = w
        sq += w * w
    out[:] = 0.0
    on_grid = 0.0
    for p in range(n_part):  # the histogram: the one pass that cannot be vectorised
        lab = labels[p]
        if lab >= 0.0:
            out[int(lab)] += w_row[p]
            on_grid += w_row[p]
    for c in range(n_cells):
        out32[c] = out[c]
    outside_out[r] = max(1.0 - on_grid, 0.0)
    return swept, 1.0 / sq


@njit(cache=True, nogil=True)
def move_destinations(sonar_cell, actions, move_dest, move_off, off_grid):  # pragma: no cover
    """``move`` mode: the cell (B, K) each sonar goes to, ``move_dest[sonar_cell, actions]``,
    and ``off_grid`` (B, K) <- ``move_off[sonar_cell, actions]`` (the moves that would leave
    the grid), as the numpy fancy indexing, without its per-call cost."""
    n_env, n_son = actions.shape
    dest = np.empty((n_env, n_son), dtype=np.int64)
    for b in range(n_env):
        for k in range(n_son):
            c, a = sonar_cell[b, k], actions[b, k]
            dest[b, k] = move_dest[c, a]
            off_grid[b, k] = move_off[c, a]
    return dest


@njit(cache=True, nogil=True)
def advance_and_detect(dest, duration, st, ep):  # pragma: no cover
    """Clock, sonar state and detection of one step, per environment (``st`` the
    :class:`~subsearch_env.types.SearchState`, ``ep`` the
    :class:`~subsearch_env.types.EpisodeConstants`).

    Moves the sonars to ``dest``, advances ``clock`` by ``duration`` and ``steps`` by one,
    records the track, places each target at the new time (linear between the trajectory
    samples ``times``; -1 off the grid) and finds every undetected target in a swept cell:
    with probability q per look: look k at target j in step i succeeds when
    ``draws[b, i, j, k] < q[k]`` (the episode's pre-drawn uniforms). A sweep that would end
    after ``horizon_s`` is no look.

    Returns:
        factor (B, K): 1 - q of each look (1 for a sweep that ended after the horizon);
        detected (B, T) bool: targets found by this step's looks.
    """
    clock, steps, sonar_cell, track = st.clock, st.steps, st.sonar_cell, st.track
    target_cell, found = st.target_cell, st.found
    targets_xy, times, q, draws = ep.targets_xy, ep.times, ep.q, ep.draws
    cell_size, nx, ny, horizon_s = ep.cell_size, ep.nx, ep.ny, ep.horizon_s
    n_env, n_son = dest.shape
    n_tgt = found.shape[1]
    n_times = times.shape[0]
    horizon_steps = track.shape[1] - 1
    factor = np.ones((n_env, n_son))
    detected = np.zeros((n_env, n_tgt), dtype=np.bool_)
    for b in range(n_env):
        t = clock[b] + duration[b]
        clock[b] = t
        steps[b] += 1
        row = min(steps[b], horizon_steps)
        for k in range(n_son):
            sonar_cell[b, k] = dest[b, k]
            track[b, row, k] = dest[b, k]
        ok = t <= horizon_s + 1e-6
        if ok:
            for k in range(n_son):
                factor[b, k] = 1.0 - q[k]
        # the sample interval holding t (times are increasing; t is clipped to the span)
        tc = min(max(t, times[0]), times[n_times - 1])
        i = 0
        while i < n_times - 2 and times[i + 1] <= tc:
            i += 1
        w = (tc - times[i]) / (times[i + 1] - times[i])
        for j in range(n_tgt):
            x = targets_xy[b, j, i, 0] * (1.0 - w) + targets_xy[b, j, i + 1, 0] * w
            y = targets_xy[b, j, i, 1] * (1.0 - w) + targets_xy[b, j, i + 1, 1] * w
            cell = _label(x, y, cell_size, nx, ny)
            target_cell[b, j] = cell
            if found[b, j] or not ok or cell < 0:
                continue
            for k in range(n_son):
                if dest[b, k] == cell and draws[b, row, j, k] < q[k]:
                    detected[b, j] = True
            if detected[b, j]:
                found[b, j] = True
    return factor, detected


@njit(cache=True, nogil=True)
def settle_step(swept, alive, detected, duration, st, ep):  # pragma: no cover
    """Rewards, costs, success probability and episode ends of one step.

    ``swept`` (B, T) or (B, 1) (one for all targets): detection probability of this
    step's looks under the predicted belief; ``alive`` (B, T): targets undetected before
    the step. Each target found pays
    ``detection_reward * (1 - detection_decay * (t - t0) / (horizon - t0))`` to every sonar
    (``expected``: its detection probability instead); each sonar pays
    ``cost_per_step * duration / step_s``.
    Also writes ``elapsed`` (B, 1) float32, the observed fraction of the search window, and
    ``n_found`` (B,), the targets found so far.

    Returns rewards (B, K), terminated (B,), truncated (B,).
    """
    clock, found, cost, prob_success = st.clock, st.found, st.cost, st.prob_success
    elapsed, n_found = st.elapsed, st.n_found
    t0, horizon_s, step_s = ep.t0, ep.horizon_s, ep.step_s
    detection_reward, cost_per_step, expected = ep.detection_reward, ep.cost_per_step, ep.expected
    decay = ep.detection_decay
    n_env, n_tgt = found.shape
    n_son = cost_per_step.shape[0]
    rewards = np.empty((n_env, n_son))
    terminated = np.empty(n_env, dtype=np.bool_)
    truncated = np.empty(n_env, dtype=np.bool_)
    for b in range(n_env):
        t = clock[b]
        frac = min(max((t - t0) / (horizon_s - t0), 0.0), 1.0)
        elapsed[b, 0] = frac
        value = detection_reward * (1.0 - decay * frac)
        p_any = 0.0
        events = 0.0
        all_found = True
        count = 0
        for j in range(n_tgt):
            p = swept[b, min(j, swept.shape[1] - 1)] if alive[b, j] else 0.0
            p_any += p
            events += p if expected else (1.0 if detected[b, j] else 0.0)
            all_found = all_found and found[b, j]
            count += 1 if found[b, j] else 0
        n_found[b] = count
        prob_success[b] = 1.0 - (1.0 - prob_success[b]) * (1.0 - min(p_any, 1.0))
        scale = duration[b] / step_s
        for k in range(n_son):
            c = cost_per_step[k] * scale
            cost[b, k] += c
            rewards[b, k] = value * events - c
        terminated[b] = all_found
        truncated[b] = (not all_found) and not (t < horizon_s - 1e-6)
    return rewards, terminated, truncated


@njit(cache=True, nogil=True)
def poisson_search_step(dest, duration, st, ep, prior, out, threaded):  # pragma: no cover
    """One step with the Poisson belief: :func:`advance_and_detect`, :func:`poisson_step`
    (``threaded``: :func:`poisson_step_threads`) and :func:`settle_step` in one call
    (``prior``: :class:`~subsearch_env.types.RingPrior`, ``out``:
    :class:`~subsearch_env.types.BeliefOut`). Returns rewards, terminated, truncated,
    detected."""
    alive = ~st.found
    factor, detected = advance_and_detect(dest, duration, st, ep)
    # (prior.pmf_index and prior.centre_index may be ``st.steps`` itself: they are read
    # after the advance)
    if threaded:
        swept = poisson_step_threads(
            prior.pmf, prior.pmf_index, prior.centres, prior.centre_index, prior.inv_counts,
            prior.ring_of, prior.renormalise, prior.relax, prior.survival, dest, factor,
            out.belief, out.obs, out.outside,
        )
    else:
        swept = poisson_step(
            prior.pmf, prior.pmf_index, prior.centres, prior.centre_index, prior.inv_counts,
            prior.ring_of, prior.renormalise, prior.relax, prior.survival, dest, factor,
            out.belief, out.obs, out.outside,
        )
    rewards, terminated, truncated = settle_step(swept.reshape(-1, 1), alive, detected,
                                                 duration, st, ep)
    return rewards, terminated, truncated, detected


@njit(cache=True, nogil=True)
def particle_search_step(dest, duration, st, ep, pos, weights, out, threaded):  # pragma: no cover
    """One step with the particle belief (the clouds already drifted to the new time):
    :func:`advance_and_detect`, :func:`particle_step` (``threaded``:
    :func:`particle_step_threads`) and :func:`settle_step` in one call.
    Returns rewards, terminated, truncated, detected and each filter's ESS."""
    alive = ~st.found
    factor, detected = advance_and_detect(dest, duration, st, ep)
    n_tgt = st.found.shape[1]
    if threaded:
        swept, ess = particle_step_threads(pos, weights, n_tgt, dest, factor, ep.cell_size,
                                           ep.nx, ep.ny, out.belief, out.obs, out.outside)
    else:
        swept, ess = particle_step(pos, weights, n_tgt, dest, factor, ep.cell_size, ep.nx,
                                   ep.ny, out.belief, out.obs, out.outside)
    rewards, terminated, truncated = settle_step(swept.reshape(-1, n_tgt), alive, detected,
                                                 duration, st, ep)
    return rewards, terminated, truncated, detected, ess
