"""Speed of the drift kernel: particle-steps per second, and the ratio to a plain kernel.

    python benchmarks/drift_speed.py [--particles 10000] [--hours 8] [--dt 60] [--repeats 3]
                                     [--busy N]

Times :meth:`subsearch_env.drift.DriftModel.advance` on 10,000 particles for 8 simulated
hours at dt = 60 s (480 sub-steps), and, in the same run, a straightforward numpy kernel
written below: the same equations, the same implicit step and the same random draws, but
written plainly on (n, 3) arrays with fresh temporaries and ``np.interp`` for the density.
It prints both rates, their ratio, and the largest position difference between the two
(a check that they integrate the same physics). Cases: pure diffusion (K = 10 m^2/s, no
current, no perturbation: the case most users of drift models run), the paper's (constant
perturbation, no diffusion) and one with every random process on (OU perturbation and
diffusion).

Then the cost of reading the current from a file: the ``ionian-sample`` preset (a Copernicus
-style ``uo``/``vo`` file with time and depth axes, GEBCO-style bathymetry, T/S profile file)
against the same scenario with a constant mean current instead of the file, both through
the fast kernel. It prints the slowdown ratio (the issue's limit is 3x), once with all
particles at one time (the usual case: the two bracketing time slices are blended once per
step) and once with per-particle times spread over an hour (as when episodes of different
ages share one state: full 4-D interpolation). A third line adds the bathymetry and profile
files (against a flat seabed and the built-in profile): the seabed look-up under every
particle, and the drift's resting test after it. (With the vectorised kernel (2026-12,
2-core AVX-512 machine) the numpy look-ups had become the cost: the ionian runs with a
constant current 24 -> 41 M particle-steps/s, with the file 12 -> 15 and 9.4 -> 11 (4-D),
slowdowns 2.0x -> 2.8x and 2.5x -> 3.7x, past the 3x limit; no files 53 -> 179. With the
interpolation and the bathymetry look-up compiled as well (same machine, spread of 3
runs): constant current 41 -> 75-83, the file 15 -> 49-54, 4-D 11 -> 48-49, so the
slowdowns are 1.5x-1.7x and 1.7x, and all three files against none 11.7x -> 3.2x-3.4x.)

Last, the search environment's call: ``advance(state, 1800, rng, dt_s=1800)`` (one implicit
sub-step per search interval) on 64,000 particles of the ``benchmark`` preset, all moving,
and 64 episodes x 1,000 particles after their sinkers came to rest. Figures (same machine,
before -> after the vectorised kernel): all moving 1.49 -> 0.48 ms per call, the mix
(15,000 moving) 0.59 -> 0.11 ms; paper-neutral at dt = 60 s 53 -> 176 M particle-steps/s,
with OU and diffusion 15 -> 21 (the normal draws dominate), paper-sinking 400 -> 1240.

At the end, the kernel figures side by side under each condition of ``_load.py``: quiet
machine with the default threads and with one thread (``threads=1``), and with ``--busy N``
N spinning background processes (default threads, one thread), interleaved in each round.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _load import header, measure, table

from subsearch_env.drift import GRAVITY_MS2, NEWTON_ITERATIONS, DriftModel, DriftState
from subsearch_env.scenario import load_scenario


def reference_advance(
    model: DriftModel, st: DriftState, duration_s: float, rng: np.random.Generator, dt: float
) -> DriftState:
    """Plain, unoptimised kernel: physically the same as ``DriftModel.advance``."""
    sc = model.scenario
    dens = model.density
    depth_tab = dens.depth_table_m
    pos, vel, pert = st.position, st.velocity, st.perturbation
    tau, big_k = sc.perturbation_correlation_s, sc.diffusivity_m2s
    for h in model.substeps(duration_s, dt):
        if st.resting.all():
            st.time_s += h
            continue
        if tau > 0:
            noise = rng.standard_normal((2, len(st))).T
            pert[:] = (
                pert * math.exp(-h / tau)
                + model.perturbation_std_ms * math.sqrt(1 - math.exp(-2 * h / tau)) * noise
            )
        water = st.current + pert
        depth = -pos[:, 2]
        rho = np.interp(depth, depth_tab, dens.rho_table)
        cell = np.clip(np.floor(depth / dens.dz_m), 0, dens.rho_table.size - 1).astype(int)
        drho_ddepth = dens.drho_table[cell] / dens.dz_m
        m_eff = st.mass + st.added_mass_coefficient * rho * st.volume
        a_z = GRAVITY_MS2 * (rho * st.volume - st.mass) / m_eff
        k = st.drag_area * rho / m_eff
        omega2 = GRAVITY_MS2 * st.volume * drho_ddepth / m_eff
        c = h * k
        beta = h * h * omega2
        w = vel - np.column_stack([water, np.zeros(len(st))])
        w[:, 2] += h * a_z
        wh = np.sqrt(w[:, 0] ** 2 + w[:, 1] ** 2)
        wz = np.abs(w[:, 2])
        s_h = 2 * wh / (1 + np.sqrt(1 + 4 * c * wh))
        s_z = 2 * wz / (1 + beta + np.sqrt((1 + beta) ** 2 + 4 * c * wz))
        s = np.maximum(s_h, s_z)
        for _ in range(NEWTON_ITERATIONS):
            q1 = 1 / (1 + c * s)
            q2 = 1 / (1 + beta + c * s)
            r = np.sqrt(wh**2 * q1**2 + wz**2 * q2**2)
            dr = c * (wh**2 * q1**3 + wz**2 * q2**3) / np.maximum(r, 1e-300)
            s = s - (s - r) / (1 + dr)
        q1 = 1 / (1 + c * s)
        q2 = 1 / (1 + beta + c * s)
        new = np.empty_like(vel)
        new[:, 0] = w[:, 0] * q1 + water[:, 0]
        new[:, 1] = w[:, 1] * q1 + water[:, 1]
        new[:, 2] = w[:, 2] * q2
        new[st.resting] = 0.0
        vel[:] = new
        pos += h * vel
        if big_k > 0:
            step = math.sqrt(2 * big_k * h) * rng.standard_normal((2, len(st))).T
            step[st.resting] = 0.0
            pos[:, :2] += step
        st.time_s += h
        surf = pos[:, 2] >= 0
        pos[surf, 2] = 0.0
        vel[surf, 2] = np.minimum(vel[surf, 2], 0.0)
        bottom = -model.seabed.depth_at(pos[:, 0], pos[:, 1])
        hit = (pos[:, 2] <= bottom) & ~st.resting
        st.resting[hit] = True
        vel[hit] = 0.0
        pos[hit, 2] = bottom[hit]
    return st


def _time(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--hours", type=float, default=8.0)
    ap.add_argument("--dt", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--busy", type=int, default=0,
                    help="also measure with N background processes spinning")
    args = ap.parse_args()
    n, duration = args.particles, args.hours * 3600.0
    cases = {
        "pure diffusion (K = 10 m^2/s, no current, no perturbation)": diffusion_scenario(),
        "paper-neutral (constant perturbation, K = 0)": load_scenario("paper-neutral"),
        "paper-neutral + OU (tau 1 h) + K = 0.1 m^2/s": load_scenario(
            "paper-neutral", perturbation_correlation_s=3600.0, diffusivity_m2s=0.1
        ),
        "paper-sinking (all rest after ~46 min)": load_scenario("paper-sinking"),
    }
    steps = len(DriftModel(load_scenario("paper-neutral")).substeps(duration, args.dt))
    print(
        f"{n} particles, {args.hours:g} h at dt = {args.dt:g} s ({steps} sub-steps); "
        f"best of {args.repeats}"
    )
    for label, scen in cases.items():
        model = DriftModel(scen)
        start = model.initial_state(n, np.random.default_rng(0))
        fast = start.copy()
        ref = start.copy()

        def run_fast(model=model, start=start, out=fast) -> None:
            st = start.copy()
            model.advance(st, duration, np.random.default_rng(1), dt_s=args.dt)
            out.put(slice(None), st)

        def run_ref(model=model, start=start, out=ref) -> None:
            st = start.copy()
            reference_advance(model, st, duration, np.random.default_rng(1), args.dt)
            out.put(slice(None), st)

        t_fast = _time(run_fast, args.repeats)
        t_ref = _time(run_ref, args.repeats)
        rate_fast = n * steps / t_fast
        rate_ref = n * steps / t_ref
        diff = float(np.abs(fast.position - ref.position).max())
        print(
            f"  {label}\n    kernel    {rate_fast / 1e6:7.1f} M particle-steps/s "
            f"({t_fast:.3f} s)\n    reference {rate_ref / 1e6:7.1f} M particle-steps/s "
            f"({t_ref:.3f} s)\n    ratio     {rate_fast / rate_ref:7.2f}x   "
            f"max |position difference| {diff:.2e} m"
        )
    file_current_ratio(n, duration, args.dt, args.repeats, steps)
    env_step_cost(max(args.repeats, 3) * 20)
    conditions_table(cases, n, duration, args.dt, args.repeats, args.busy, steps)


def diffusion_scenario():
    """Pure horizontal diffusion, K = 10 m^2/s: no mean current, no perturbation."""
    return load_scenario(
        "paper-neutral", diffusivity_m2s=10.0, perturbation_speed_ms=(0.0, 0.0),
        mean_current_ms=(0.0, 0.0),
    )


def conditions_table(cases, n: int, duration: float, dt: float, repeats: int, busy: int,
                     steps: int) -> None:
    """The kernel's rates under every condition (quiet / busy, default / one thread)."""
    sample = load_scenario("ionian-sample")
    spread = np.random.default_rng(2).uniform(0.0, 3600.0, n)
    runs = {label.split(" (")[0]: (scen, None) for label, scen in cases.items()}
    runs["ionian-sample, current file"] = (sample, None)
    runs["ionian-sample, current file, 4-D"] = (sample, spread)

    def rate(scen, times):
        start = DriftModel(scen).initial_state(n, np.random.default_rng(0))
        if times is not None:
            start.time_s[:] = times

        models = {}

        def run(th) -> float:
            if th not in models:
                models[th] = DriftModel(scen, threads=th)
            model = models[th]
            st = start.copy()
            t = time.perf_counter()
            model.advance(st, duration, np.random.default_rng(1), dt_s=dt)
            return n * steps / (time.perf_counter() - t)

        return run

    fig, loads = measure({k: rate(*v) for k, v in runs.items()}, busy, repeats)
    print(f"\nparticle-steps/s (M) under each condition, best of {repeats} interleaved rounds;")
    print(header(busy, loads))
    rows = [(k, {c: fig[c][k] / 1e6 for c in fig}, "M/s") for k in runs]
    print(table(rows, busy))


def file_current_ratio(n: int, duration: float, dt: float, repeats: int, steps: int) -> None:
    """Slowdown of the kernel when the mean current comes from a NetCDF file."""
    sample = load_scenario("ionian-sample")
    constant = sample.replace(current_file=None, mean_current_ms=(0.05, -0.02))
    no_files = constant.replace(bathymetry_file=None, profile_file=None)
    spread = np.random.default_rng(2).uniform(0.0, 3600.0, n)

    def timer(scen, times=None):
        model = DriftModel(scen)
        start = model.initial_state(n, np.random.default_rng(0))
        if times is not None:
            start.time_s[:] = times

        def run() -> None:
            model.advance(start.copy(), duration, np.random.default_rng(1), dt_s=dt)

        return run

    runs = {
        "constant": timer(constant),
        "file": timer(sample),
        "file-4d": timer(sample, spread),
        "constant-4d": timer(constant, spread),
        "no-files": timer(no_files),
    }
    best = {k: math.inf for k in runs}
    for _ in range(repeats):  # interleaved, so background load hits all alike
        for k, fn in runs.items():
            best[k] = min(best[k], _time(fn, 1))
    print("  ionian-sample: the mean current from its file vs a constant mean current")
    for label, f, c, note in (
        ("one time for all particles ", "file", "constant", "limit 3x"),
        ("per-particle times (4-D)   ", "file-4d", "constant-4d", "limit 3x"),
        ("all three files vs no files", "file", "no-files", "incl. the bathymetry look-up"),
    ):
        print(
            f"    {label}  {n * steps / best[f] / 1e6:5.1f} vs {n * steps / best[c] / 1e6:5.1f}"
            f" M particle-steps/s: slowdown {best[f] / best[c]:4.2f}x ({note})"
        )


def env_step_cost(repeats: int) -> None:
    """Time per ``advance(state, 1800, rng, dt_s=1800)`` call on 64,000 particles."""
    template = load_scenario("benchmark")
    episode = template.sample_episode(np.random.default_rng(0))
    model = DriftModel(episode)
    moving = model.initial_state(64_000, np.random.default_rng(1))
    model.advance(moving, episode.t0_s, np.random.default_rng(2))
    rng = np.random.default_rng(3)
    episodes = [template.sample_episode(rng) for _ in range(64)]
    mix = model.initial_states(episodes, 1000, [np.random.default_rng(i) for i in range(64)])
    model.advance(mix, episode.t0_s + 3 * 1800.0, rng, dt_s=1800.0)  # sinkers at rest

    def step(start: DriftState) -> float:
        st = start.copy()
        return _time(lambda: model.advance(st, 1800.0, rng, dt_s=1800.0), 1)

    # the moving cloud is restored before every call (it would sink and rest)
    t_moving = min(step(moving) for _ in range(repeats))
    t_mix = _time(lambda: model.advance(mix, 1800.0, rng, dt_s=1800.0), repeats)
    print("  the environment's call: advance(state, 1800 s, dt_s=1800 s), 64,000 particles")
    cases = (("all moving", t_moving, moving), ("64 episodes, sinkers resting", t_mix, mix))
    for label, t, st in cases:
        active = int(np.count_nonzero(~st.resting))
        print(
            f"    {label:29s} {t * 1e3:6.3f} ms per call  ({active} moving, "
            f"{t / max(active, 1) * 1e9:5.2f} ns per moving particle)"
        )


if __name__ == "__main__":
    main()
