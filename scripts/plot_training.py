"""Draw a training curve to PNG from the TensorBoard scalars of ``subsearch train`` runs.

    python scripts/plot_training.py runs/k1/tb --out docs/training-k1.png
    python scripts/plot_training.py runs/k1/tb runs/k4/tb --label K=1 --label K=4 \\
        --reference 0.45 --out docs/training.png

For each run (a ``tb`` directory, or any directory holding event files), two panels against
the agent steps: the validation success rate (``eval/success_rate``, held-out episodes,
deterministic policy) and the mean training episode return (``rollout/ep_rew_mean``).
``--reference`` draws a horizontal line (e.g. greedy's success on the same episodes).
Reads the events with TensorBoard's own reader (``EventAccumulator``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import (  # noqa: E402
    EventAccumulator,
)

TAGS = (("eval/success_rate", "validation success rate"),
        ("rollout/ep_rew_mean", "training episode return"))


def scalars(logdir: Path) -> dict[str, tuple[list[int], list[float]]]:
    """{tag: (steps, values)} of every event file under ``logdir`` (runs resumed into the
    same directory are merged, later values of a step winning)."""
    merged: dict[str, dict[int, float]] = {}
    files = sorted(logdir.rglob("events.out.tfevents.*"), key=lambda p: p.stat().st_mtime)
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            merged.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return {t: (sorted(d), [d[s] for s in sorted(d)]) for t, d in merged.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("logdirs", nargs="+", type=Path)
    p.add_argument("--label", action="append", default=[], help="one per logdir")
    p.add_argument("--reference", type=float, action="append", default=[],
                   help="horizontal line on the success panel (e.g. greedy's rate)")
    p.add_argument("--reference-label", action="append", default=[])
    p.add_argument("--out", type=Path, default=Path("docs/training.png"))
    a = p.parse_args(argv)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, d in enumerate(a.logdirs):
        label = a.label[i] if i < len(a.label) else str(d)
        data = scalars(d)
        for ax, (tag, _) in zip(axes, TAGS, strict=True):
            if tag in data:
                steps, values = data[tag]
                ax.plot(steps, values, marker="o" if tag.startswith("eval") else None,
                        ms=3, label=label)
    for j, r in enumerate(a.reference):
        name = a.reference_label[j] if j < len(a.reference_label) else f"reference {r:.3f}"
        axes[0].axhline(r, ls="--", color=f"C{len(a.logdirs) + j}", label=name)
    for ax, (_, title) in zip(axes, TAGS, strict=True):
        ax.set_xlabel("agent steps")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
