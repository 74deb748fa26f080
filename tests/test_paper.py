"""``subsearch paper``: the reduced report has every section and figure, is deterministic,
the Boltzmann fit recovers known parameters, and the committed report is what the command
writes (full size, behind ``SUBSEARCH_FULL=1``)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from train.cli import main
from train.paper import TIMING_PREFIX, boltzmann, boltzmann_fit, write_report

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "paper"
REDUCED = dict(particles=40, episodes=8, policy_episodes=4, hours=4.0, seed=0, progress=False)
SECTIONS = (
    "## 1. §4.2 Monte Carlo drift (Figs 4-7)",
    "## 2. §4.3 search with two sonars (Fig 9, Fig 10 left)",
    "## 3. Table 1 and Fig 10 right: the number of sonars",
    "## 4. Table 2: equipment cost-effectiveness (eq 7-13)",
    "## 5. The §4.3 case with the other policies",
    "## 6. Differences from the paper",
)
FIGURES = {
    "fig4-7_neutral_constant.png", "fig4-7_neutral_redrawn.png", "fig4-7_drift_constant.png",
    "fig4-7_drift_redrawn.png", "fig4-7_sink7a_constant.png", "fig4-7_sink7b_constant.png",
    "fig6_density.png", "fig9_constant_track.png", "fig9_constant_time.png",
    "fig9_redrawn_track.png", "fig9_redrawn_time.png", "fig10_sonars.png",
    "policies_1.png", "policies_3.png",
}


def _without_timing(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith(TIMING_PREFIX))


def _linked_images(text: str) -> set[str]:
    return set(re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text))


# ------------------------------------------------------------------------- Boltzmann fit
def test_boltzmann_fit_recovers_known_parameters():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 10.0, 41)
    truth = (0.02, 0.85, 3.5, 0.9)
    y = boltzmann(x, *truth) + rng.normal(0.0, 0.01, x.size)
    fit = boltzmann_fit(x, y)
    assert fit.ok
    for got, want, se in zip(fit.params, truth, fit.stderr, strict=True):
        assert np.isfinite(se) and se > 0
        assert abs(got - want) < 4 * se + 1e-9, (fit.params, fit.stderr)
        assert abs(got - want) < 0.05 * max(abs(want), 1.0)
    assert fit.r2 > 0.99
    exact = boltzmann_fit(x, boltzmann(x, *truth))  # noise-free: the parameters themselves
    np.testing.assert_allclose(exact.params, truth, rtol=1e-5, atol=1e-6)
    assert exact.r2 == pytest.approx(1.0, abs=1e-9)


def test_boltzmann_fit_reports_a_failure_instead_of_raising():
    fit = boltzmann_fit([0.0, 1.0, 2.0], [0.0, 0.5, 1.0])  # 3 points, 4 parameters
    assert not fit.ok and "points" in fit.message


# ------------------------------------------------------------------------- the report
@pytest.fixture(scope="module")
def reduced(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper")
    return write_report(out, **REDUCED)


def test_reduced_report_has_every_section_and_figure(reduced):
    text = reduced.read_text(encoding="utf-8")
    positions = [text.index(s) for s in SECTIONS]
    assert positions == sorted(positions)
    linked = _linked_images(text)
    assert linked == FIGURES
    for name in linked:
        png = reduced.parent / name
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # the paper's printed numbers are quoted beside ours
    for printed in ("2.87%", "11.23%", "17.34%", "24.00%", "24.69%", "1.438", "2.367",
                    "about 0.3 km", "nearly 1 km"):
        assert printed in text, printed
    assert sum(line.startswith(TIMING_PREFIX) for line in text.splitlines()) == 1
    assert "nan" not in text.lower().replace("nanosecond", "")


def test_regenerating_the_reduced_report_changes_nothing_but_timings(reduced, tmp_path):
    again = write_report(tmp_path, **REDUCED, figures=False)  # same numbers, no drawing
    assert _without_timing(again.read_text("utf-8")) == _without_timing(
        reduced.read_text("utf-8")
    )


def test_cli_paper_help_and_bad_out(tmp_path, capsys):
    assert main(["paper", "--help"]) == 0
    assert "report.md" in capsys.readouterr().out
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("x")
    assert main(["paper", "--out", str(not_a_dir), "--no-progress"]) == 2
    assert "not a directory" in capsys.readouterr().err


@pytest.mark.skipif(not os.environ.get("SUBSEARCH_FULL"), reason="set SUBSEARCH_FULL=1")
def test_committed_report_is_what_the_command_writes(tmp_path):
    """docs/paper/report.md is the output of the command's defaults (a few minutes)."""
    committed = (COMMITTED / "report.md").read_text(encoding="utf-8")
    fresh = write_report(tmp_path, progress=False).read_text(encoding="utf-8")
    assert _without_timing(fresh) == _without_timing(committed)
    for name in _linked_images(committed):
        assert (COMMITTED / name).is_file(), name
