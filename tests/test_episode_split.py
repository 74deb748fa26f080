"""scripts/episode_split.py: the groups, the paired differences, and a run end to end."""

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

PATH = Path(__file__).resolve().parents[1] / "scripts" / "episode_split.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("episode_split", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(text: str, label: str) -> list[str]:
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == label:
            return cells
    raise AssertionError(f"no row {label!r} in\n{text}")


def test_table_counts_each_group_and_pairs_the_policies(script):
    """Six known episodes: the success rates and the paired difference of each group."""
    facts = {"sinking": np.array([True, True, False, False, False, False]),
             "distance_km": np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
             "current_ms": np.array([0.1, 0.1, 0.2, 0.2, 0.3, 0.3])}
    records = {"greedy": SimpleNamespace(detected=np.array([1, 1, 0, 0, 1, 0], dtype=bool)),
               "ppo": SimpleNamespace(detected=np.array([1, 1, 1, 1, 0, 0], dtype=bool))}
    text = script.table(records, facts, "ppo")
    everything = _row(text, "all")
    assert everything[:4] == ["all", "6", "50.0%", "66.7%"]
    # differences 0, 0, 1, 1, -1, 0: mean 1/6, sd 0.7528, half-width 1.96 sd / sqrt(6)
    assert everything[4] == "+16.7 [-43.6, +76.9] pp"
    assert _row(text, "sinking (rests on the seabed)")[:4] == [
        "sinking (rests on the seabed)", "2", "100.0%", "100.0%"]
    drifting = _row(text, "neutral (drifts)")
    assert drifting[1:4] == ["4", "25.0%", "50.0%"]
    # terciles of the distance: every episode in exactly one of the three groups
    labels = [g for g, _ in script.groups(facts)]
    masks = dict(script.groups(facts))
    thirds = [m for g, m in masks.items() if g.startswith("distance")]
    assert len(thirds) == 3 and (np.sum(thirds, axis=0) == 1).all()
    assert len(labels) == 9


def test_a_run_writes_its_table_and_rows(script, tmp_path, capsys):
    """Four episodes of two policies: the table (the argv recorded, the 'all' row of four
    episodes) and one per-episode CSV row each, the facts of each seed's own episode."""
    out, rows = tmp_path / "split.md", tmp_path / "rows.csv"
    argv = ["--episodes", "4", "--seed", "3", "--policies", "greedy,random", "--policy",
            "random", "--out", str(out), "--csv", str(rows)]
    assert script.main(argv) == 0
    text = out.read_text()
    assert " ".join(argv) in text and _row(text, "all")[1] == "4"
    lines = rows.read_text().splitlines()
    assert lines[0].split(",")[:4] == ["seed", "sinking", "distance_km", "current_ms"]
    assert len(lines) == 5
    with pytest.raises(SystemExit):
        script.main(["--episodes", "4", "--policies", "greedy", "--policy", "ppo"])
    assert "must be among --policies" in capsys.readouterr().err
