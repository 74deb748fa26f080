"""``subsearch render``: an animated GIF of one seeded episode played by a policy.

One frame per step, drawn after the step: the belief (viridis, scaled to its maximum;
searched cells dimmed), each sonar's track and current cell (coloured frame), the true
target (revealed in the picture only: a white cross, red once found; the policy never sees
it) and, in the title, the step, the time since the loss of contact and the moment of
detection. Frames come from :func:`subsearch_env.render.render_frame`; the animation is
matplotlib's ``FuncAnimation`` written with ``PillowWriter``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from train.args import (
    Subcommand,
    check_output_path,
    dedent,
    integer,
    parse_override,
    positive_float,
    positive_int,
)

__all__ = ["RENDER", "Frame", "animate", "play_frames"]


@dataclass
class Frame:
    """One step of the episode: the image after the step and what the title says."""

    image: np.ndarray
    step: int
    hours: float
    detected: bool


def play_frames(policy: str = "greedy", seed: int = 0, *, scenario: str = "benchmark",
                sonars: int = 1, overrides: dict[str, Any] | None = None,
                policy_kwargs: dict[str, Any] | None = None) -> list[Frame]:
    """Play one episode (env reset with ``seed``) and return one :class:`Frame` per step."""
    from agents import make_policy
    from subsearch_env import SubSearchEnv, parallel_env
    from subsearch_env.render import render_frame
    from train.evaluate import _policy_info, policy_seed, team_episode

    kw = dict(overrides or {})
    frames: list[Frame] = []
    if sonars == 1:
        env = SubSearchEnv(scenario=scenario, **kw)
        obs, info = env.reset(seed=seed)
        pol = make_policy(policy, env=env, **(policy_kwargs or {}))
        pol.reset(seed=policy_seed(seed))
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(pol.act(obs, _policy_info(info)))
            done = term or trunc
            core = env.unwrapped.core
            frames.append(Frame(render_frame(core, 0), int(info["step"]),
                                float(info["elapsed_s"]) / 3600.0, bool(info["detected"])))
    else:
        env = parallel_env(n_sonars=sonars, scenario=scenario, **kw)
        pol = make_policy(policy, env=env, **(policy_kwargs or {}))
        for _, infos in team_episode(env, pol, seed):
            first = next(iter(infos.values()))
            core = env.unwrapped.core
            frames.append(Frame(render_frame(core, 0), int(first["step"]),
                                float(first["elapsed_s"]) / 3600.0, bool(first["detected"])))
    env.close()
    return frames


def animate(frames: list[Frame], out: str | os.PathLike[str], title: str = "",
            fps: float = 4.0) -> Path:
    """Write the frames as an animated GIF (one GIF frame per :class:`Frame`), atomically."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    from subsearch_env.plots import atomic_output

    if not frames:
        raise ValueError("no frames to animate")
    found = next((f for f in frames if f.detected), None)
    fig = Figure(figsize=(5.0, 5.4), dpi=80)
    ax = fig.add_subplot()
    ax.set_axis_off()
    im = ax.imshow(frames[0].image, interpolation="nearest")
    text = ax.set_title(f"{title}\nstep", fontsize=10)  # two lines, for the layout
    fig.tight_layout()

    def draw(i: int):
        f = frames[i]
        im.set_data(f.image)
        state = ""
        if found is not None and f.detected:
            state = " · DETECTED" if f.step == found.step else f" · found at step {found.step}"
        text.set_text(f"{title}\nstep {f.step}, t = {f.hours:.1f} h{state}")
        text.set_color("red" if state else "black")
        return im, text

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    out = Path(out)
    with atomic_output(out) as tmp:
        anim.save(os.fspath(tmp), writer=PillowWriter(fps=fps))
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    from agents import POLICIES

    p.add_argument("--policy", default="greedy", choices=sorted(POLICIES),
                   help="policy to play (default: %(default)s)")
    p.add_argument("--seed", type=integer, default=0, metavar="S",
                   help="env seed of the episode (default: %(default)s)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.gif",
                   help="the animated GIF to write")
    p.add_argument("--scenario", default="benchmark", metavar="NAME|FILE.toml",
                   help="preset name or scenario TOML file (default: %(default)s)")
    p.add_argument("--sonars", type=positive_int, default=1, metavar="K",
                   help="number of sonars (K > 1: the PettingZoo team env) (default: 1)")
    p.add_argument("--ppo-path", type=Path, metavar="FILE",
                   help="weights of the 'ppo' policy (.pt + .json card; or an SB3 .zip, "
                   "unpickled: trusted files only) (default: the shipped policy)")
    p.add_argument("--fps", type=positive_float, default=4.0,
                   help="frames per second (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", type=parse_override,
                   default=[], metavar="KEY=VALUE",
                   help="override a scenario field (TOML value); repeatable")


def run(args: argparse.Namespace) -> int:
    check_output_path(args.out, "--out")
    kwargs = {"path": os.fspath(args.ppo_path)} if args.ppo_path is not None else {}
    frames = play_frames(args.policy, args.seed, scenario=args.scenario, sonars=args.sonars,
                         overrides=dict(args.overrides), policy_kwargs=kwargs)
    title = f"{args.policy} on {args.scenario}, seed {args.seed}"
    animate(frames, args.out, title, args.fps)
    found = next((f.step for f in frames if f.detected), None)
    print(f"{len(frames)} steps, " + (f"detected at step {found}" if found else "not detected")
          + f"; wrote {args.out}")
    return 0


RENDER = Subcommand(
    name="render",
    help="animated GIF of one seeded episode (belief, sonar tracks, target, detection)",
    description=dedent(
        """
        Play one seeded episode with a policy and write an animated GIF, one frame per step:
        the belief, the sonar tracks, the true target (revealed in the picture only) and the
        moment of detection.
        """
    ),
    epilog=dedent(
        """
        examples:
          subsearch render --policy greedy --seed 3 --out greedy.gif
          subsearch render --policy ppo --ppo-path runs/k1/policy.pt --seed 3 --out ppo.gif
          subsearch render --policy greedy --sonars 4 --seed 0 --out team.gif
        """
    ),
    add_arguments=add_arguments,
    run=run,
)
