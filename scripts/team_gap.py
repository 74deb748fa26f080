"""Where a team network loses its teacher's value: the network, the team planner and
hybrids of the two on the same episodes, and how often the planner agrees with itself.

    python scripts/team_gap.py agents/pretrained/ppo-benchmark-k4.pt --episodes 1000 \\
        --seed 2 --switch 6 --workers 2
    python scripts/team_gap.py agents/pretrained/ppo-benchmark-k4.pt --self-agreement \\
        --episodes 80 --seed 2

The episodes are those of ``subsearch evaluate --seed S``; seed 2 is neither the
evaluation's (0) nor the selection's (1). The env gets the network's observation options
(its model card), which change no episode.

**Switch** (the default). The success rate, on the same episodes, of:
- the network alone and the planner alone;
- the network for the first ``--switch`` steps, then the planner, which plans afresh from
  the state the network left (as a DAgger round does);
- the planner for the first ``--switch`` steps, then the network.

Each is printed with its paired difference to the planner [95% bootstrap CI]. What a
hybrid gains over the network alone is what the network loses in the phase the planner
took over. With ``--variants``, two more planners: one that plans afresh at every step
from the env's belief (a policy of the current state only, like the network), and one
that plans on ``--copies`` copies of the cloud, each drifted with its own noise (weights
divided among them: a forecast with less sampling noise).

**Self-agreement** (``--self-agreement``). The planner plays the episodes. At every step
after the first it also plans afresh from the state its own plan reached, with new drift
noise for the cloud's forecast, and the share of the fresh plans' first moves equal to the
plan's is printed by phase: how far the planner's labels are a function of the state. On
the same states the network's share of the plan's moves is printed beside it. A clone of
the plan cannot be expected to agree with it more than the planner agrees with itself.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages

import agents  # noqa: E402
from agents.planner import PlannerPolicy  # noqa: E402

PHASES = ((1, 6), (6, 12), (12, 10**6))  # steps: the transit, then the search


def _step_of(spec, observation: dict[str, Any]) -> int:
    """Steps already taken, from any agent's ``time`` (the elapsed fraction)."""
    first = next(iter(observation.values()))
    return int(round(float(first["time"][0]) * spec.horizon_steps))


class SwitchPolicy:
    """Policy ``first`` ("ppo" or "planner") for the first ``switch`` steps, the other one
    after; the planner plans afresh when it takes over."""

    needs_env = True

    def __init__(self, spec, env=None, index: int = 0, *, network: str, first: str,
                 switch: int) -> None:
        if first not in ("ppo", "planner"):
            raise ValueError(f"first={first!r} is not one of ['planner', 'ppo']")
        self.spec, self.first, self.switch = spec, first, int(switch)
        self.planner = agents.make_policy("planner", env=env)
        self.network = agents.make_policy("ppo:" + network, env=env)

    def reset(self, seed: int | None = None) -> None:
        self.planner.reset(seed=seed)
        self.network.reset(seed=seed)

    def act(self, observation, info=None):
        step = _step_of(self.spec, observation)
        network_now = (step < self.switch) == (self.first == "ppo")
        if network_now:
            return self.network.act(observation, info)
        if step == self.switch and self.first == "ppo":
            self.planner._moves = None  # plan afresh from the network's state
        return self.planner.act(observation, info)


class SelfAgreementProbe(PlannerPolicy):
    """The planner, playing; at every later step it also records a fresh plan's first moves
    and the network's moves, each against the plan's (class attribute ``records``: rows of
    step, then K flags fresh == plan, then K flags network == plan)."""

    records: list[tuple[int, ...]] = []

    def __init__(self, spec, env=None, index: int = 0, *, network: str) -> None:
        super().__init__(spec, env=env, index=index)
        self.network = agents.make_policy("ppo:" + network, env=env)
        self._observation: dict[str, Any] | None = None

    def _start_episode(self, seed: int | None = None) -> None:
        super()._start_episode(seed)
        self.network.reset(seed=seed)

    def act(self, observation, info=None):
        self._observation = observation
        return super().act(observation, info)

    def plan(self, view) -> np.ndarray:
        moves = super().plan(view)
        step = _step_of(self.spec, self._observation)
        left = self.spec.horizon_steps - step
        if step > 0 and left > 0:
            own_seed = self._seed
            self._seed = own_seed + 1_000_003 * step  # new drift noise, as a new plan gets
            fresh = self._plan_team(view.cells, left)[:, 0]
            self._seed = own_seed
            net = self.network.act(self._observation, None)
            net = np.array([net[a] for a in self.spec.agents])
            self.records.append((step, *(fresh == moves), *(net == moves)))
        return moves


class ReplanningPlanner(PlannerPolicy):
    """The planner, planning afresh at every step from the env's belief and playing only
    the plan's first moves: a function of the current state."""

    def plan(self, view) -> np.ndarray:
        self._moves = None
        return super().plan(view)


class CopiesPlanner(PlannerPolicy):
    """The planner on ``copies`` copies of the belief's cloud, each drifted on with its own
    noise, the weights divided among them."""

    def __init__(self, spec, env=None, index: int = 0, *, copies: int) -> None:
        super().__init__(spec, env=env, index=index)
        self.copies = int(copies)

    def cloud(self):
        cloud, weights = super().cloud()
        R = self.copies
        return cloud.take(np.tile(np.arange(len(weights)), R)), np.tile(weights, R) / R


agents.POLICIES["_team_gap_switch"] = SwitchPolicy
agents.POLICIES["_team_gap_replan"] = ReplanningPlanner
agents.POLICIES["_team_gap_copies"] = CopiesPlanner
agents.POLICIES["_team_gap_probe"] = SelfAgreementProbe


def _play(job: tuple[str, list[int], int, dict[str, Any], dict[str, Any]]):
    from train.evaluate import play

    name, seeds, sonars, overrides, kwargs = job
    SelfAgreementProbe.records = []
    rec = play(name, seeds, sonars=sonars, overrides=overrides, policy_kwargs=kwargs)
    return rec.detected.copy(), list(SelfAgreementProbe.records)


def play_split(name: str, seeds: list[int], sonars: int, overrides: dict[str, Any],
               kwargs: dict[str, Any], workers: int) -> tuple[np.ndarray, np.ndarray]:
    """Play ``name`` on ``seeds`` in ``workers`` processes (contiguous shares, joined in
    order): each episode's success, and the probe's records."""
    shares = [s.tolist() for s in np.array_split(np.asarray(seeds), workers) if len(s)]
    jobs = [(name, s, sonars, overrides, kwargs) for s in shares]
    if len(jobs) == 1:
        parts = [_play(jobs[0])]
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(len(jobs),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            parts = list(pool.map(_play, jobs))
    detected = np.concatenate([p[0] for p in parts])
    records = np.array([r for p in parts for r in p[1]], dtype=np.int64).reshape(-1, 1 + 2 * sonars)
    return detected, records


def main(argv: list[str] | None = None) -> int:
    from agents.ppo import observation_options
    from train.evaluate import bootstrap_ci, episode_seeds

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("network", help="an exported team network (.pt with its .json card)")
    p.add_argument("--sonars", type=int, default=4)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=2, help="as subsearch evaluate --seed")
    p.add_argument("--switch", type=int, default=6, help="the step the hybrids switch at")
    p.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    p.add_argument("--variants", action="store_true",
                   help="also the planner replanning every step and on --copies copies")
    p.add_argument("--copies", type=int, default=4, help="cloud copies (default 4)")
    p.add_argument("--self-agreement", action="store_true",
                   help="the planner's agreement with itself, not the switch table")
    a = p.parse_args(argv)
    for name, v, lo in (("sonars", a.sonars, 2), ("episodes", a.episodes, 1),
                        ("switch", a.switch, 1), ("workers", a.workers, 1),
                        ("copies", a.copies, 1)):
        if v < lo:
            raise ValueError(f"{name}={v}: expected an integer >= {lo}")
    seeds = episode_seeds(a.seed, a.episodes)
    over = observation_options(a.network, a.sonars)
    run = dict(seeds=seeds, sonars=a.sonars, overrides=over, workers=a.workers)
    print(f"{a.episodes} episodes of seed {a.seed}, K = {a.sonars}, network {a.network}")
    if a.self_agreement:
        _, rec = play_split("_team_gap_probe", kwargs={"network": a.network}, **run)
        K = a.sonars
        print(f"{len(rec)} planner steps after the first; share of moves equal to the plan's")
        print(f"{'steps':>10} {'states':>7} {'fresh plan':>11} {'network':>8}")
        for lo, hi in (*PHASES, (1, 10**6)):
            m = (rec[:, 0] >= lo) & (rec[:, 0] < hi)
            label = f"{lo}-{min(hi, 10**3) - 1}" if hi < 10**6 else f"{lo}+"
            if m.any():
                print(f"{label:>10} {int(m.sum()):>7} {rec[m, 1:1 + K].mean():>11.3f} "
                      f"{rec[m, 1 + K:].mean():>8.3f}")
        return 0
    rows = {
        "network": ("ppo:" + a.network, {}),
        "planner": ("planner", {}),
        f"network to step {a.switch}, then planner": (
            "_team_gap_switch", {"network": a.network, "first": "ppo", "switch": a.switch}),
        f"planner to step {a.switch}, then network": (
            "_team_gap_switch", {"network": a.network, "first": "planner",
                                 "switch": a.switch}),
    }
    if a.variants:
        rows["planner, replanning every step"] = ("_team_gap_replan", {})
        rows[f"planner on {a.copies} cloud copies"] = ("_team_gap_copies",
                                                       {"copies": a.copies})
    found = {label: play_split(name, kwargs=kw, **run)[0].astype(float)
             for label, (name, kw) in rows.items()}
    base = found["planner"]
    print(f"{'policy':>34} {'success':>8}   Δ vs planner [95% CI]")
    for label, d in found.items():
        lo, hi = bootstrap_ci(d - base, seed=a.seed)
        print(f"{label:>34} {d.mean():>8.1%}   {100 * (d - base).mean():+.1f} "
              f"[{100 * lo:+.1f}, {100 * hi:+.1f}] pp")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
