"""Evaluation harness: every policy plays the same seeded episodes; success, time, cost.

Protocol. Episode i of an evaluation with seed ``s`` is the first episode of an environment
reset with ``seed = episode_seeds(s, N)[i]``, so every policy faces the same target on it
(the target is drawn at reset from the env's own stream, before any action), and the first
M episodes of an N-episode run are those of an M-episode run. Single-sonar runs are batched
over :class:`~subsearch_env.SubSearchVectorEnv` (one policy instance per sub-environment;
sub-environment b reset with seed s plays exactly ``SubSearchEnv.reset(seed=s)``); multi-sonar
runs (``sonars=K > 1``) play :func:`~subsearch_env.parallel_env` one episode at a time, the
team planned jointly. Policies get the observation and ``info`` without ``target_cell``;
the evaluator reads ``detected``, ``elapsed_s`` and ``cost`` from ``info``. Policies with their
own randomness are reset with a seed derived from the episode's.

Per policy (``Evaluation.summary``):

* ``success_rate``: fraction of episodes in which the target is found within the horizon,
  with a 95% bootstrap CI (``scipy.stats.bootstrap``, BCa, fixed generator);
* ``mean_time_to_detect_s`` / ``median_time_to_detect_s``: time from the first search t0 to
  the detection (``info["elapsed_s"] - t0`` at the detecting step), over the successes;
* ``restricted_mean_time_s``: mean of min(T, tau) over all episodes, tau = horizon - t0 (an
  undetected episode counts tau: the restricted mean survival time, censored at the horizon);
* ``mean_cost``: equipment cost of the episode (``info["cost"]``, summed over the sonars);
  ``cost_per_success``: total cost over the number of successes;
* ``mean_return``: episode return (K sonars: the mean of the agents' returns);
* ``paired_success_diff_vs_greedy``: [estimate, lo, hi] of the mean paired difference in
  success against ``greedy`` on the same episodes (greedy is always evaluated: it is the
  reference), and the same for the restricted mean time;
* ``detection_curve``: the fraction of episodes detected by each time (the cumulative
  detection probability against elapsed time of the paper's Fig 9b/10).

``planner`` (played by default where it can: a particle belief, ``move`` actions, one target)
plans the best whole path on the belief's own particle cloud (:mod:`agents.planner`): the
most a policy that sees only the belief can be expected to reach, up to its search.

``oracle`` (played by default) knows the target's true path: it is the perfect-information
bound, labelled "oracle (perfect information, bound)" in every table and plot (``label`` in
the JSON), and never the reference (Δ stays against greedy).

Outputs (each written atomically: temporary file, then ``os.replace``): JSON (sorted keys,
floats with 10 significant digits: the same evaluation writes the same bytes), a Markdown
table and a figure of the detection curves.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from train.args import (
    Subcommand,
    dedent,
    integer,
    parse_override,
    positive_int,
    report_paths,
    unit_interval,
)

__all__ = [
    "check_policy_kwargs",
    "check_run",
    "parse_policy_option",
    "policy_options",
    "write_report",
    "EVALUATE",
    "DEFAULT_POLICIES",
    "default_policies",
    "EpisodeRecords",
    "Evaluation",
    "add_arguments",
    "bootstrap_ci",
    "episode_seeds",
    "evaluate",
    "play",
    "run",
    "summarise",
]

DEFAULT_POLICIES = (
    "greedy", "greedy-discounted", "sweep", "expanding-square", "sector", "random", "planner",
    "ppo", "oracle",
)
REFERENCE = "greedy"


def default_policies(scenario: Any, action_mode: str = "move", n_targets: int = 1) -> list[str]:
    """:data:`DEFAULT_POLICIES` that can play this case: ``planner`` plans on a particle
    cloud in ``move`` mode for one target, so it is left out elsewhere (asked for by name
    there, it raises)."""
    fits = scenario.belief_mode == "particle" and action_mode == "move" and n_targets == 1
    return [n for n in DEFAULT_POLICIES if fits or n != "planner"]
#: Names shown in tables and plots: the oracle uses hidden information (the target's path).
LABELS = {"oracle": "oracle (perfect information, bound)"}
N_RESAMPLES = 4000
_FLOAT_DIGITS = 10


# ------------------------------------------------------------------------------ seeds
def episode_seeds(seed: int, n: int) -> list[int]:
    """The env seeds of the n episodes of an evaluation seeded ``seed`` (a prefix-stable
    sequence: the first m of n are the m of a shorter run; distinct seeds do not overlap)."""
    if n == 0:
        return []
    state = np.random.SeedSequence([int(seed), 0x5EA5C4]).generate_state(n, dtype=np.uint32)
    return [int(v) for v in state]


def policy_seed(env_seed: int) -> int:
    """The seed a policy is reset with on the episode of env seed ``env_seed``."""
    return int(np.random.SeedSequence([int(env_seed), 0xA9E47]).generate_state(1)[0])


def _policy_info(info: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in info.items() if k != "target_cell"}


def team_episode(env: Any, policy: Any, seed: int) -> Iterator[tuple[dict, dict]]:
    """Play one episode of the PettingZoo team env ``env`` (reset with ``seed``) with
    ``policy`` (reset with :func:`policy_seed`, shown each agent's info without
    ``target_cell``); yields each step's ``(rewards, infos)`` by agent, the env's state
    (its core) as the step left it."""
    obs, infos = env.reset(seed=seed)
    policy.reset(seed=policy_seed(seed))
    while env.agents:
        actions = policy.act(obs, {a: _policy_info(v) for a, v in infos.items()})
        obs, rewards, _, _, infos = env.step(actions)
        yield rewards, infos


class _SlotInfo(Mapping):
    """Sub-environment ``b``'s ``info`` from the vector env's batched info, read lazily and
    without ``target_cell`` (which a policy must never see)."""

    __slots__ = ("_infos", "_keys", "_b")

    def __init__(self, infos: dict[str, Any], keys: list[str], b: int) -> None:
        self._infos, self._keys, self._b = infos, keys, b

    def __getitem__(self, key: str) -> Any:
        if key not in self._keys:
            raise KeyError(key)
        return self._infos[key][self._b]

    def __iter__(self):
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)


# ------------------------------------------------------------------------------ playing
@dataclass
class EpisodeRecords:
    """Per-episode outcomes of one policy, arrays over the episodes (in seed order)."""

    seeds: np.ndarray
    detected: np.ndarray  # bool
    time_to_detect_s: np.ndarray  # NaN when not detected
    cost: np.ndarray
    ret: np.ndarray
    steps: np.ndarray


def _empty_records(seeds: Sequence[int]) -> EpisodeRecords:
    n = len(seeds)
    return EpisodeRecords(
        seeds=np.asarray(seeds, dtype=np.int64),
        detected=np.zeros(n, dtype=bool),
        time_to_detect_s=np.full(n, np.nan),
        cost=np.zeros(n),
        ret=np.zeros(n),
        steps=np.zeros(n, dtype=np.int64),
    )


def _make_env_kwargs(action_mode, travel_cost, overrides) -> dict[str, Any]:
    kw = dict(overrides or {})
    kw["action_mode"] = action_mode
    if travel_cost is not None:
        kw["travel_cost"] = travel_cost
    return kw


def play(
    policy: str,
    seeds: Sequence[int],
    *,
    scenario: Any = "benchmark",
    sonars: int = 1,
    action_mode: str = "move",
    travel_cost: bool | None = None,
    overrides: dict[str, Any] | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    batch: int = 64,
    on_episode: Callable[[], None] | None = None,
) -> EpisodeRecords:
    """Play policy ``policy`` (a name of :data:`agents.POLICIES`) on the episodes of the env
    ``seeds``; returns its :class:`EpisodeRecords`. ``overrides``: scenario fields and env
    options (e.g. ``equipment``); ``on_episode`` is called once per finished episode."""
    env_kw = _make_env_kwargs(action_mode, travel_cost, overrides)
    if policy == "ppo" or policy.startswith("ppo:"):
        # the observation options it was trained with (they change no episode)
        from agents.ppo import observation_options

        path = policy[4:] if policy.startswith("ppo:") else (policy_kwargs or {}).get("path")
        env_kw.update(observation_options(path, sonars))
    if sonars == 1:
        return _play_vector(policy, seeds, scenario, env_kw, policy_kwargs or {}, batch,
                            on_episode)
    return _play_team(policy, seeds, scenario, sonars, env_kw, policy_kwargs or {}, on_episode)


def _play_vector(policy, seeds, scenario, env_kw, policy_kwargs, batch, on_episode):
    from agents import EnvSpec, make_policy
    from subsearch_env import SubSearchVectorEnv

    seeds = list(seeds)
    rec = _empty_records(seeds)
    if not seeds:
        return rec
    B = max(1, min(int(batch), len(seeds)))
    venv = SubSearchVectorEnv(B, scenario=scenario, **env_kw)
    t0 = venv.scenario.t0_s
    spec = EnvSpec.of(venv)
    policies = [make_policy(policy, env=venv, spec=spec, index=b, **policy_kwargs)
                for b in range(B)]
    for start in range(0, len(seeds), B):
        chunk = seeds[start : start + B]
        n = len(chunk)
        padded = chunk + [chunk[-1]] * (B - n)  # spare slots replay the last seed, unread
        obs, infos = venv.reset(seed=padded)
        for b in range(n):
            policies[b].reset(seed=policy_seed(chunk[b]))
        active = np.zeros(B, dtype=bool)
        active[:n] = True
        ret = np.zeros(B)
        steps = np.zeros(B, dtype=np.int64)
        info_keys = [k for k in infos if not k.startswith("_") and k != "target_cell"]
        while active.any():
            actions = np.zeros(B, dtype=np.int64)
            for b in np.flatnonzero(active):
                ob = {k: v[b] for k, v in obs.items()}
                inf = _SlotInfo(infos, info_keys, int(b))
                actions[b] = policies[b].act(ob, inf)
            obs, rewards, terminated, truncated, infos = venv.step(actions)
            ret[active] += rewards[active]
            steps[active] += 1
            done = active & (terminated | truncated)
            for b in np.flatnonzero(done):
                i = start + b
                rec.detected[i] = bool(infos["detected"][b])
                if rec.detected[i]:
                    rec.time_to_detect_s[i] = float(infos["elapsed_s"][b]) - t0
                rec.cost[i] = float(infos["cost"][b])
                rec.ret[i] = ret[b]
                rec.steps[i] = steps[b]
                if on_episode is not None:
                    on_episode()
            active &= ~done
    venv.close()
    return rec


def _play_team(policy, seeds, scenario, sonars, env_kw, policy_kwargs, on_episode):
    from agents import make_policy
    from subsearch_env import parallel_env

    seeds = list(seeds)
    rec = _empty_records(seeds)
    env = parallel_env(n_sonars=sonars, scenario=scenario, **env_kw)
    t0 = env.unwrapped.scenario.t0_s
    pol = make_policy(policy, env=env, **policy_kwargs)
    for i, s in enumerate(seeds):
        total, steps, last = 0.0, 0, None
        for rewards, infos in team_episode(env, pol, s):
            total += float(np.mean(list(rewards.values())))
            steps += 1
            last = infos
        first = next(iter(last.values()))
        rec.detected[i] = bool(first["detected"])
        if rec.detected[i]:
            rec.time_to_detect_s[i] = float(first["elapsed_s"]) - t0
        rec.cost[i] = float(sum(v["cost"] for v in last.values()))
        rec.ret[i] = total
        rec.steps[i] = steps
        if on_episode is not None:
            on_episode()
    env.close()
    return rec


def _play_share(policy: str, seeds: list[int], kwargs: dict[str, Any]) -> EpisodeRecords:
    """:func:`play` in a worker process of ``evaluate(workers=...)``: one thread for numba
    and torch, so that the workers share the cores instead of spinning against each other."""
    from train.play import use_threads

    use_threads(1)
    return play(policy, seeds, **kwargs)


def _joined(parts: Sequence[EpisodeRecords]) -> EpisodeRecords:
    """Records of consecutive shares of the seeds, in that order, as one."""
    return EpisodeRecords(**{f: np.concatenate([getattr(r, f) for r in parts])
                             for f in EpisodeRecords.__dataclass_fields__})


def _play_all(names, seeds, kwargs_of, workers: int, bar) -> dict[str, EpisodeRecords]:
    """Every policy of ``names`` on ``seeds``: in this process, or with ``workers`` > 1 in
    that many processes, each a contiguous share of the seeds (every episode is a function
    of its seed alone, so the records are the same for any count)."""
    if workers <= 1 or len(seeds) < 2:
        records = {}
        for name in names:
            bar.set_postfix_str(name)
            records[name] = play(name, seeds, **kwargs_of(name), on_episode=bar.update)
        return records
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    shares = [[int(s) for s in part] for part in np.array_split(np.asarray(seeds), workers)
              if len(part)]
    # spawn: fresh interpreters, no copy of this process's torch and numba thread pools
    with ProcessPoolExecutor(len(shares), mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = {pool.submit(_play_share, name, share, kwargs_of(name)): (name, i)
                for name in names for i, share in enumerate(shares)}
        done: dict[tuple[str, int], EpisodeRecords] = {}
        for job in as_completed(jobs):
            done[jobs[job]] = job.result()
            bar.update(len(shares[jobs[job][1]]))
    return {name: _joined([done[name, i] for i in range(len(shares))]) for name in names}


# ------------------------------------------------------------------------------ statistics
def paired_text(x: np.ndarray, y: np.ndarray, seed: int = 0) -> str:
    """``"+d [lo, hi] pp"``: the mean of ``x - y`` (per-episode successes, paired) in
    percentage points with its :func:`bootstrap_ci`."""
    d = np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64)
    lo, hi = bootstrap_ci(d, seed=seed)
    return f"{100 * d.mean():+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] pp"


def bootstrap_ci(x: np.ndarray, seed: int, confidence: float = 0.95) -> tuple[float, float]:
    """95% bootstrap CI of the mean of ``x`` (BCa; percentile if BCa is undefined); a
    constant sample gives [x, x]; an empty one NaNs."""
    from scipy import stats

    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    # scipy >= 1.15 takes ``rng``; older versions the same generator as ``random_state``.
    rng_kw = "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = stats.bootstrap(
                (x,),
                np.mean,
                n_resamples=N_RESAMPLES,
                confidence_level=confidence,
                method=method,
                **{rng_kw: np.random.default_rng(seed)},
            )
        lo, hi = res.confidence_interval
        if math.isfinite(lo) and math.isfinite(hi):
            return float(lo), float(hi)
    return math.nan, math.nan


def _seed_of(base: int, *parts: str) -> list[int]:
    return [int(base)] + [zlib.crc32(p.encode()) for p in parts]


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def _restricted(r: EpisodeRecords, window_s: float) -> np.ndarray:
    """Each episode's time to detection censored at ``window_s`` (tau when undetected)."""
    return np.where(r.detected, np.minimum(r.time_to_detect_s, window_s), window_s)


def _paired(r: EpisodeRecords, ref: EpisodeRecords, window_s: float, ci, tag: str,
            names: tuple[str, str]) -> tuple[list[float], list[float]]:
    """Paired differences of ``r`` against ``ref`` on the same episodes: success and
    restricted mean time, each [estimate, lo, hi]; ``tag`` keys their bootstrap seeds."""
    if not np.array_equal(ref.seeds, r.seeds):
        raise ValueError(f"policy {names[0]!r} played other episodes than {names[1]!r}")
    d = r.detected.astype(np.float64) - ref.detected.astype(np.float64)
    dt = _restricted(r, window_s) - _restricted(ref, window_s)
    return ([_mean(d), *ci(d, f"paired-success{tag}")],
            [_mean(dt), *ci(dt, f"paired-rmst{tag}")])


def summarise(
    records: dict[str, EpisodeRecords], window_s: float, seed: int = 0,
    curve_times_s: np.ndarray | None = None, against: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Per-policy statistics (module docstring) from the per-episode records; ``window_s``
    is tau = horizon - t0; ``curve_times_s`` the times (since t0) of the detection curve;
    ``against``: a second policy of ``records`` to pair every policy with, beside greedy
    (``paired_success_diff_vs_against``, ``paired_restricted_time_diff_vs_against_s``)."""
    ref = records.get(REFERENCE)
    if against is not None and against not in records:
        raise ValueError(f"against={against!r} is not one of the policies played: "
                         f"{sorted(records)}")
    out: dict[str, dict[str, Any]] = {}
    if curve_times_s is None:
        curve_times_s = np.linspace(0.0, window_s, 49)
    for name, r in records.items():
        def ci(x, metric, name=name):
            return list(bootstrap_ci(x, _seed_of(seed, name, metric)))

        success = r.detected.astype(np.float64)
        ttd = r.time_to_detect_s[r.detected]
        restricted = _restricted(r, window_s)
        n_success = int(r.detected.sum())
        entry: dict[str, Any] = {
            "episodes": int(len(success)),
            "successes": n_success,
            "success_rate": _mean(success),
            "success_ci": ci(success, "success"),
            "mean_time_to_detect_s": _mean(ttd),
            "mean_time_to_detect_ci": ci(ttd, "ttd"),
            "median_time_to_detect_s": float(np.median(ttd)) if n_success else math.nan,
            "restricted_mean_time_s": _mean(restricted),
            "restricted_mean_time_ci": ci(restricted, "rmst"),
            "mean_cost": _mean(r.cost),
            "mean_cost_ci": ci(r.cost, "cost"),
            "cost_per_success": float(r.cost.sum() / n_success) if n_success else math.nan,
            "mean_return": _mean(r.ret),
            "mean_return_ci": ci(r.ret, "return"),
            "mean_steps": _mean(r.steps),
            "label": LABELS.get(name, name),
        }
        if ref is not None:
            (entry["paired_success_diff_vs_greedy"],
             entry["paired_restricted_time_diff_vs_greedy_s"]) = _paired(
                r, ref, window_s, ci, "", (name, REFERENCE))
        if against is not None:
            (entry["paired_success_diff_vs_against"],
             entry["paired_restricted_time_diff_vs_against_s"]) = _paired(
                r, records[against], window_s, ci, "-against", (name, against))
        times = np.asarray(curve_times_s, dtype=np.float64)
        detected_t = np.sort(ttd)
        prob = np.searchsorted(detected_t, times + 1e-6, side="right") / max(len(success), 1)
        entry["detection_curve"] = {"time_s": times.tolist(), "probability": prob.tolist()}
        out[name] = entry
    return out


# ------------------------------------------------------------------------------ results
def _clean(obj: Any) -> Any:
    """JSON-ready: numpy to Python, floats to 10 significant digits, NaN/inf to null."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return float(f"{v:.{_FLOAT_DIGITS}g}") if math.isfinite(v) else None
    return obj


@dataclass
class Evaluation:
    """An evaluation's settings, per-episode records and summary."""

    scenario: str
    episodes: int
    seed: int
    sonars: int
    action_mode: str
    t0_s: float
    window_s: float
    step_s: float
    records: dict[str, EpisodeRecords]
    summary: dict[str, dict[str, Any]]
    settings: dict[str, Any] = field(default_factory=dict)
    against: str | None = None  # a second policy every one is paired with, beside greedy

    def to_dict(self) -> dict[str, Any]:
        extra = {} if self.against is None else {"against": self.against}
        return _clean(
            {
                **extra,
                "scenario": self.scenario,
                "episodes": self.episodes,
                "seed": self.seed,
                "sonars": self.sonars,
                "action_mode": self.action_mode,
                "t0_s": self.t0_s,
                "window_s": self.window_s,
                "reference": REFERENCE,
                "settings": self.settings,
                "policies": self.summary,
            }
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, indent=2, allow_nan=False) + "\n"

    def markdown(self) -> str:
        """The results table (times in hours from the first search t0)."""

        def h(v):
            return "–" if v is None or not math.isfinite(v) else f"{v / 3600:.2f}"

        def pct(v):
            return "–" if v is None or not math.isfinite(v) else f"{100 * v:.1f}%"

        def num(v, fmt="{:.3f}"):
            return "–" if v is None or not math.isfinite(v) else fmt.format(v)

        def pp(diff):
            return (f"| {num(100 * diff[0], '{:+.1f}')} [{num(100 * diff[1], '{:+.1f}')}, "
                    f"{num(100 * diff[2], '{:+.1f}')}] pp ")

        vs = "" if self.against is None else f" and against {self.against}"
        head = "" if self.against is None else f" Δ success vs {self.against} [95% CI] |"
        lines = [
            f"Scenario `{self.scenario}`, {self.episodes} episodes (seed {self.seed}), "
            f"{self.sonars} sonar{'s' if self.sonars > 1 else ''}, `{self.action_mode}` "
            f"actions; times from the first search t0, horizon {self.window_s / 3600:.3g} h; "
            f"95% bootstrap CIs; Δ is paired against greedy{vs}"
            + ("; the oracle knows the target's path (the bound, not a searcher)."
               if "oracle" in self.summary else "."),
            "",
            "| policy | success [95% CI] | Δ success vs greedy [95% CI] |" + head
            + " mean TTD (h) | median TTD (h) | restricted mean time (h) | mean cost "
            "| cost / success | mean return |",
            "|---|---|---|---|---|---|---|---|---|" + ("" if self.against is None else "---|"),
        ]
        for name, e in self.summary.items():
            lo, hi = e["success_ci"]
            diff = e.get("paired_success_diff_vs_greedy", [math.nan] * 3)
            other = ("" if self.against is None
                     else pp(e.get("paired_success_diff_vs_against", [math.nan] * 3)))
            lines.append(
                f"| {LABELS.get(name, name)} | {pct(e['success_rate'])} [{pct(lo)}, {pct(hi)}] "
                + pp(diff) + other
                + f"| {h(e['mean_time_to_detect_s'])} | {h(e['median_time_to_detect_s'])} "
                f"| {h(e['restricted_mean_time_s'])} | {num(e['mean_cost'])} "
                f"| {num(e['cost_per_success'])} | {num(e['mean_return'])} |"
            )
        return "\n".join(lines) + "\n"

    def figure(self):
        """Matplotlib figure: cumulative detection probability against time since the loss
        of contact, one line per policy (the form of the paper's Fig 9b/10)."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.0, 4.5))
        ax = fig.add_subplot()
        for name, e in self.summary.items():
            curve = e["detection_curve"]
            t = (np.asarray(curve["time_s"]) + self.t0_s) / 3600.0
            style = {"color": "k", "ls": "--"} if name in LABELS else {}
            ax.step(t, curve["probability"], where="post", label=LABELS.get(name, name),
                    **style)
        ax.set_xlabel("time since loss of contact (h)")
        ax.set_ylabel("cumulative probability of detection")
        ax.set_xlim(0.0, (self.t0_s + self.window_s) / 3600.0)
        ax.set_ylim(0.0, 1.0)
        ax.grid(alpha=0.3)
        ax.set_title(
            f"{self.scenario}: {self.episodes} seeded episodes, {self.sonars} sonar(s), "
            f"{self.action_mode} actions",
            fontsize=10,
        )
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        return fig

    def write(
        self,
        json_path: str | os.PathLike[str] | None = None,
        markdown_path: str | os.PathLike[str] | None = None,
        plot_path: str | os.PathLike[str] | None = None,
    ) -> list[Path]:
        """Write the requested outputs atomically; returns the paths written."""
        return write_report(self, json_path, markdown_path, plot_path)


def check_run(episodes: Any, sonars: Any) -> None:
    """A ValueError unless ``episodes`` and ``sonars`` are integers >= 1."""
    for name, value in (("episodes", episodes), ("sonars", sonars)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name}={value!r}: expected an integer >= 1")


def write_report(report: Any, json_path=None, markdown_path=None, plot_path=None) -> list[Path]:
    """Write a report's ``to_json()``, ``markdown()`` and ``figure()`` to the paths given
    (atomically); returns the paths written."""
    from subsearch_env.plots import atomic_output, save_figure

    written = []
    for path, text in ((json_path, report.to_json), (markdown_path, report.markdown)):
        if path is None:
            continue
        body = text()
        with atomic_output(path) as tmp:
            Path(tmp).write_text(body, encoding="utf-8")
        written.append(Path(path))
    if plot_path is not None:
        save_figure(report.figure(), plot_path)
        written.append(Path(plot_path))
    return written


def policy_options(name: str) -> list[str]:
    """The constructor arguments a user may set for policy ``name`` (``policy_kwargs``,
    ``subsearch evaluate --policy-set``): those of its class but what :func:`make_policy`
    passes itself (the spec, the env and index of a policy that reads the env, the file of
    a ``PREFIX:PATH`` policy)."""
    import importlib

    from agents import LOADERS, POLICIES

    if name in POLICIES and name != "ppo":
        cls, fixed = POLICIES[name], ("spec", "env", "index")
    else:  # "ppo" (a factory of PPOPolicy) or PREFIX:PATH
        prefix = "ppo" if name == "ppo" else name.partition(":")[0]
        module_name, _, cls_name = LOADERS[prefix].partition(":")
        cls = getattr(importlib.import_module(module_name), cls_name)
        params = list(inspect.signature(cls).parameters)
        fixed = ("spec",) if name == "ppo" else tuple(params[:2])  # (spec, its file)
    return [k for k in inspect.signature(cls).parameters if k not in fixed]


def check_policy_kwargs(names: Sequence[str], policy_kwargs: Mapping[str, Mapping]) -> None:
    """ValueError unless every key of ``policy_kwargs`` is one of the policies ``names``
    and every argument one its constructor takes (:func:`policy_options`)."""
    for name, kwargs in policy_kwargs.items():
        if name not in names:
            raise ValueError(f"policy_kwargs names policy {name!r}, which is not one of the "
                             f"policies played: {list(names)}")
        allowed = policy_options(name)
        for key in kwargs:
            if key not in allowed:
                raise ValueError(f"policy_kwargs[{name!r}]: {key!r} is not an option of "
                                 f"{name}; its options: {allowed}")


def evaluate(
    scenario: Any = "benchmark",
    policies: Sequence[str] | None = None,
    *,
    episodes: int = 200,
    seed: int = 0,
    sonars: int = 1,
    action_mode: str = "move",
    travel_cost: bool | None = None,
    overrides: dict[str, Any] | None = None,
    policy_kwargs: dict[str, dict[str, Any]] | None = None,
    batch: int = 64,
    progress: bool = False,
    against: str | None = None,
    workers: int = 1,
) -> Evaluation:
    """Play every policy (plus ``greedy``, the reference) on the same ``episodes`` seeded
    episodes and summarise (module docstring). ``policies``: None for
    :func:`default_policies`. ``policy_kwargs``: constructor arguments by policy name
    (e.g. ``{"greedy-discounted": {"discount": 0.9}}``; :func:`policy_options` lists
    them). ``against``: one of the policies, which every policy is also paired with (e.g.
    a shipped policy against new candidates).
    ``workers``: processes that play the episodes, each a contiguous share of them on one
    thread (2 on a 2-core machine: about twice as fast); the results are the same to the
    byte for any count."""
    from agents import POLICIES, is_policy_name
    from subsearch_env.gym_env import CORE_OPTIONS
    from subsearch_env.scenario import Scenario, load_scenario

    check_run(episodes, sonars)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers={workers!r} is outside the allowed range [1, inf)")
    scenario_fields = {k: v for k, v in (overrides or {}).items() if k not in CORE_OPTIONS}
    scn = load_scenario(scenario, **scenario_fields)
    if policies is None:
        policies = default_policies(scn, action_mode, (overrides or {}).get("n_targets", 1))
    names = list(dict.fromkeys(policies))
    for name in names:
        if not is_policy_name(name):
            raise ValueError(f"policy={name!r} is not one of {sorted(POLICIES)} nor "
                             "ppo:PATH or rllib:PATH")
    if REFERENCE not in names:
        names.insert(0, REFERENCE)
    if against is not None and against not in names:
        raise ValueError(f"against={against!r} is not one of the policies: {names}")
    policy_kwargs = policy_kwargs or {}
    check_policy_kwargs(names, policy_kwargs)
    label = scenario.name if isinstance(scenario, Scenario) else str(scenario)
    seeds = episode_seeds(seed, int(episodes))
    from tqdm.auto import tqdm

    def kwargs_of(name: str) -> dict[str, Any]:
        return dict(scenario=scenario, sonars=int(sonars), action_mode=action_mode,
                    travel_cost=travel_cost, overrides=overrides,
                    policy_kwargs=policy_kwargs.get(name, {}), batch=batch)

    with tqdm(total=len(names) * len(seeds), disable=not progress, unit="ep",
              desc="evaluate", dynamic_ncols=True) as bar:
        records = _play_all(names, seeds, kwargs_of, workers, bar)
    window = scn.horizon_s - scn.t0_s
    curve_times = np.linspace(0.0, window, scn.horizon_steps + 1)
    summary = summarise(records, window, seed, curve_times, against)
    settings = {
        "overrides": {k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in sorted((overrides or {}).items())},
        "travel_cost": travel_cost,
        "policy_kwargs": {k: policy_kwargs[k] for k in sorted(policy_kwargs)},
    }
    return Evaluation(
        scenario=label,
        episodes=int(episodes),
        seed=int(seed),
        sonars=int(sonars),
        action_mode=action_mode,
        t0_s=float(scn.t0_s),
        window_s=float(window),
        step_s=float(scn.step_s),
        records=records,
        summary=summary,
        settings=settings,
        against=against,
    )


# ------------------------------------------------------------------------------ CLI
EPILOG = """
Outputs: the Markdown table is printed; --json FILE writes the results (schema below) and,
unless --markdown/--plot say otherwise, FILE's .md table and .png figure beside it.

JSON: {"scenario", "episodes", "seed", "sonars", "action_mode", "policies": {NAME:
{"success_rate", "success_ci": [lo, hi], "mean_time_to_detect_s", "median_time_to_detect_s",
"restricted_mean_time_s", "mean_cost", "cost_per_success", "mean_return",
"paired_success_diff_vs_greedy": [est, lo, hi], "detection_curve", ...}}}; with --against
NAME also "against": NAME and per policy "paired_success_diff_vs_against"; times in seconds
from the first search t0; null where undefined (no success).

examples:
  subsearch evaluate --episodes 200 --json results/benchmark.json
  subsearch evaluate --policies greedy,sweep,random --action-mode cell --episodes 100
  subsearch evaluate --sonars 3 --episodes 100 --json results/three-sonars.json
  subsearch evaluate --scenario paper-drift --set horizon_steps=16 --discount 0.9
  subsearch evaluate --policies greedy,rllib:runs/rllib/checkpoint --episodes 200
  subsearch evaluate --policies greedy,ppo:runs/a/policy.pt,ppo:runs/b/policy.pt
  subsearch evaluate --sonars 4 --policies ppo,ppo:runs/new/policy.pt --against ppo
  subsearch evaluate --sonars 4 --policies greedy,planner --policy-set planner.rounds=2
"""


def parse_policy_option(text: str) -> tuple[str, str, Any]:
    """One ``--policy-set NAME.KEY=VALUE``: a policy of ``--policies`` (the text before the
    last dot of the left side), one of its constructor arguments and a TOML value, e.g.
    ``planner.rounds=2``.

    Raises:
        argparse.ArgumentTypeError: naming what is malformed.
    """
    left, sep, raw = text.partition("=")
    name, dot, key = left.strip().rpartition(".")
    if not sep or not dot or not name:
        raise argparse.ArgumentTypeError(
            f"malformed policy option {text!r}: expected NAME.KEY=VALUE, e.g. planner.rounds=2")
    try:
        key, value = parse_override(f"{key}={raw}")
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(
            f"malformed policy option {text!r}: {str(exc).partition(': ')[2]}") from None
    return name, key, value


def _policy_list(text: str) -> list[str]:
    from agents import POLICIES, is_policy_name

    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list of policy names")
    for n in names:
        if not is_policy_name(n):
            raise argparse.ArgumentTypeError(
                f"unknown policy {n!r}; choose from {', '.join(POLICIES)}, ppo:PATH (a "
                "policy.pt of `subsearch train`) or rllib:PATH (an RLlib checkpoint of "
                "`subsearch train --backend rllib`)"
            )
    return names


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``subsearch evaluate``."""
    p.add_argument("--scenario", default="benchmark", metavar="NAME|FILE.toml",
                   help="preset name or scenario TOML file (default: %(default)s)")
    p.add_argument("--policies", type=_policy_list, default=None, metavar="A,B,...",
                   help=f"policies to compare (default: {','.join(DEFAULT_POLICIES)}; planner "
                   "only where it plays: a particle belief, move actions, one target); "
                   "greedy, the reference, is always included")
    p.add_argument("--episodes", type=positive_int, default=200, metavar="N",
                   help="seeded episodes per policy (default: %(default)s)")
    p.add_argument("--seed", type=integer, default=0, metavar="S",
                   help="evaluation seed; the same seed plays the same episodes and writes "
                   "the same JSON (default: %(default)s)")
    p.add_argument("--sonars", type=positive_int, default=1, metavar="K",
                   help="number of sonars; K > 1 plays the PettingZoo multi-sonar env "
                   "(default: %(default)s)")
    p.add_argument("--action-mode", choices=("move", "cell"), default="move",
                   help="'move' (9 moves) or 'cell' (any cell) (default: %(default)s)")
    p.add_argument("--no-travel-cost", dest="travel_cost", action="store_const", const=False,
                   default=None, help="cell mode: do not charge transit time")
    p.add_argument("--equipment", metavar="KEY",
                   help="catalog key of every sonar's platform (default: the scenario's)")
    p.add_argument("--discount", type=unit_interval, metavar="G",
                   help="per-step discount of greedy-discounted (default: the policy's, 0.7)")
    p.add_argument("--ppo-path", type=Path, metavar="FILE",
                   help="weights of the 'ppo' policy: a .pt file with its .json model card "
                   "(safe), or an SB3 .zip (unpickled: trusted files only) (default: the "
                   "shipped policy for --sonars)")
    p.add_argument("--set", dest="overrides", action="append", type=parse_override,
                   default=[], metavar="KEY=VALUE",
                   help="override a scenario field (TOML value); repeatable")
    p.add_argument("--policy-set", dest="policy_options", action="append",
                   type=parse_policy_option, default=[], metavar="NAME.KEY=VALUE",
                   help="a constructor argument of one of --policies (TOML value), e.g. "
                   "planner.rounds=2 or planner.replan_every=4; repeatable; recorded in the "
                   "JSON's settings")
    p.add_argument("--batch", type=positive_int, default=64, metavar="B",
                   help="vector-env batch size of single-sonar runs (default: %(default)s)")
    p.add_argument("--against", metavar="NAME",
                   help="one of --policies that every policy is also paired with (a column "
                   "of paired differences beside greedy's), e.g. the shipped ppo against "
                   "ppo:PATH candidates")
    p.add_argument("--workers", type=positive_int, default=1, metavar="N",
                   help="processes that play the episodes, one thread each (2 on a 2-core "
                   "machine: about twice as fast); the same results for any N (default: "
                   "%(default)s)")
    p.add_argument("--json", type=Path, metavar="FILE.json", help="write the results here")
    p.add_argument("--markdown", type=Path, metavar="FILE.md",
                   help="write the table here (default with --json: FILE.md)")
    p.add_argument("--plot", type=Path, metavar="FILE.png",
                   help="write the detection curves here (default with --json: FILE.png)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show the progress bar (stderr)")


def run(args: argparse.Namespace) -> int:
    """``subsearch evaluate``."""
    markdown, plot = report_paths(args.json, args.markdown, args.plot, "--markdown", "--plot")
    overrides = dict(args.overrides)
    if args.equipment is not None:
        overrides["equipment"] = [args.equipment] * args.sonars
    played = args.policies or DEFAULT_POLICIES  # (--discount, --ppo-path: only if played)
    kwargs: dict[str, dict[str, Any]] = {}
    if args.discount and "greedy-discounted" in played:
        kwargs["greedy-discounted"] = {"discount": args.discount}
    if args.ppo_path is not None and "ppo" in played:
        kwargs["ppo"] = {"path": os.fspath(args.ppo_path)}
    for name, key, value in args.policy_options:
        kwargs.setdefault(name, {})[key] = value
    result = evaluate(
        args.scenario,
        args.policies,
        episodes=args.episodes,
        seed=args.seed,
        sonars=args.sonars,
        action_mode=args.action_mode,
        travel_cost=args.travel_cost,
        overrides=overrides,
        policy_kwargs=kwargs,
        batch=args.batch,
        progress=args.progress,
        against=args.against,
        workers=args.workers,
    )
    written = result.write(args.json, markdown, plot)
    print(result.markdown(), end="")
    for path in written:
        print(f"wrote {path}")
    return 0


EVALUATE = Subcommand(
    name="evaluate",
    help="compare the baselines (greedy, IAMSAR patterns, random) on the same seeded episodes",
    description=dedent(
        """
        Play every policy on the same N seeded episodes (seed s: the same target for all) and
        report per policy the success rate (target found within the horizon), the mean and
        median time to detection, the restricted mean time (censored at the horizon), the
        mean equipment cost, the cost per success and the mean return, with 95% bootstrap CIs
        and the paired difference in success against the paper's greedy baseline. --sonars K
        plays the PettingZoo multi-sonar environment.
        """
    ),
    epilog=dedent(EPILOG),
    add_arguments=add_arguments,
    run=run,
)
