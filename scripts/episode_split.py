"""Where a policy wins and loses against greedy, split by episode type.

    python scripts/episode_split.py --episodes 1000 --seed 0 --policies greedy,ppo,oracle \\
        --out docs/split-k1.md
    python scripts/episode_split.py --episodes 500 --seed 0 --sonars 4 --out docs/split-k4.md

Plays the policies on the evaluation episodes with ``train.evaluate.evaluate`` (the function
behind ``subsearch evaluate``: same seeds, same episodes, same per-episode records; the
evaluation JSON keeps only the summary, so the records come from this replay), then reads
each episode's hidden facts from the env (never shown to a policy):

* **case**: ``sinking`` if the target's last two trajectory samples are equal (it rests on
  the seabed), else ``neutral`` (it drifts to the end);
* **distance**: from the sonars' start to the target at the first search t0, km;
* **current**: speed of the episode's mean current, m/s.

and prints (and with ``--out`` writes) a Markdown table: per group, the episodes, each
policy's success rate and the paired difference in success of ``--policy`` (default
``ppo``) against greedy (``--against``: a list) with a normal 95% CI. ``--csv`` writes the
per-episode table.
Distance and current are cut at their terciles on these episodes.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages


def episode_facts(seeds: list[int], scenario: str = "benchmark") -> dict[str, np.ndarray]:
    """Hidden facts of the first episode of each seed: sinking (bool), distance_km, current_ms."""
    from subsearch_env import SubSearchVectorEnv

    B = 64
    env = SubSearchVectorEnv(B, scenario=scenario)
    sink, dist, cur = [], [], []
    for start in range(0, len(seeds), B):
        chunk = seeds[start : start + B]
        env.reset(seed=chunk + [chunk[-1]] * (B - len(chunk)))
        for b in range(len(chunk)):
            ep = env.core.episodes[b]
            xy = ep.targets_xy[0]  # (n_times, 2): t = 0, then t0 + k t_i
            sink.append(bool(np.array_equal(xy[-1], xy[-2])))
            dist.append(float(np.hypot(*(xy[1] - ep.sonar_start_m))) / 1000.0)
            cur.append(float(np.hypot(*ep.scenario.mean_current_ms)))
    env.close()
    return {"sinking": np.array(sink), "distance_km": np.array(dist),
            "current_ms": np.array(cur)}


def groups(f: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    out = [("all", np.ones(len(f["sinking"]), dtype=bool)),
           ("sinking (rests on the seabed)", f["sinking"]),
           ("neutral (drifts)", ~f["sinking"])]
    for key, unit, fmt in (("distance_km", "km", "{:.1f}"), ("current_ms", "m/s", "{:.2f}")):
        x = f[key]
        q1, q2 = np.quantile(x, [1 / 3, 2 / 3])
        name = key.split("_")[0]
        out += [(f"{name} < {fmt.format(q1)} {unit}", x < q1),
                (f"{name} {fmt.format(q1)}-{fmt.format(q2)} {unit}", (x >= q1) & (x < q2)),
                (f"{name} >= {fmt.format(q2)} {unit}", x >= q2)]
    return out


def table(records: dict, f: dict[str, np.ndarray], policy: str,
          against: tuple[str, ...] = ("greedy",)) -> str:
    names = list(records)
    head = ["group", "episodes", *[f"{n} success" for n in names],
            *[f"Δ {policy} − {r} [95% CI]" for r in against]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, m in groups(f):
        n = int(m.sum())
        cells = [label, str(n)]
        cells += [f"{100 * records[k].detected[m].mean():.1f}%" for k in names]
        for r in against:
            d = records[policy].detected[m].astype(float) - records[r].detected[m]
            half = 1.96 * d.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
            cells.append(f"{100 * d.mean():+.1f} [{100 * (d.mean() - half):+.1f}, "
                         f"{100 * (d.mean() + half):+.1f}] pp")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from train.evaluate import episode_seeds, evaluate

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sonars", type=int, default=1)
    p.add_argument("--scenario", default="benchmark")
    p.add_argument("--policies", default="greedy,ppo,oracle")
    p.add_argument("--policy", default="ppo", help="the policy compared with greedy")
    p.add_argument("--against", default="greedy",
                   help="comma list of policies (among --policies) to pair --policy with, "
                   "one Δ column each")
    p.add_argument("--ppo-path", default=None)
    p.add_argument("--workers", type=int, default=1,
                   help="processes that play the episodes (subsearch evaluate --workers)")
    p.add_argument("--out", type=Path, default=None, help="write the Markdown table here")
    p.add_argument("--csv", type=Path, default=None, help="write per-episode rows here")
    a = p.parse_args(argv)
    names = [s.strip() for s in a.policies.split(",") if s.strip()]
    against = tuple(s.strip() for s in a.against.split(",") if s.strip())
    missing = [r for r in (a.policy, *against) if r not in names]
    if missing:
        p.error(f"--policy/--against {missing} must be among --policies {names}")
    kw = {"ppo": {"path": a.ppo_path}} if a.ppo_path else {}
    ev = evaluate(a.scenario, names, episodes=a.episodes, seed=a.seed, sonars=a.sonars,
                  policy_kwargs=kw, progress=True, workers=a.workers)
    seeds = episode_seeds(a.seed, a.episodes)
    f = episode_facts(seeds, a.scenario)
    text = (f"Episodes {a.episodes} of `subsearch evaluate --seed {a.seed} --sonars "
            f"{a.sonars}` on `{a.scenario}`; `python scripts/episode_split.py "
            f"{' '.join(argv) if argv else ''}`.\n\n" + table(ev.records, f, a.policy, against))
    print(text, end="")
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text, encoding="utf-8")
    if a.csv is not None:
        with open(a.csv, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["seed", *f, *[f"{n}_detected" for n in ev.records]])
            for i, s in enumerate(seeds):
                w.writerow([s, *[f[k][i] for k in f],
                            *[int(ev.records[n].detected[i]) for n in ev.records]])
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
