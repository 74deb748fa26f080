"""Tests for the ``subsearch`` command line (train/cli.py).

Most run ``main([...])`` in-process; one runs the installed console script in a subprocess to
prove the entry point works. Drift runs are tiny (200 particles, 1 hour).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from subsearch_env.economics import cost_benefit
from train.cli import SUBCOMMANDS, main, output_times, parse_override

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
TINY = ["--particles", "200", "--hours", "1", "--no-progress"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_clean_error(code, err, *needles):
    assert code == 2
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, err


# ---------------------------------------------------------------------------------- help
@pytest.mark.parametrize(
    "command, options",
    [
        (
            "simulate",
            [
                "--scenario",
                "--particles",
                "--hours",
                "--seed",
                "--dt",
                "--plot",
                "--save",
                "--set",
                "examples:",
            ],
        ),
        ("economics", ["--catalog", "examples:"]),
    ],
)
def test_subcommand_help(capsys, command, options):
    code, out, _ = run(capsys, command, "--help")
    assert code == 0
    assert out.startswith(f"usage: subsearch {command}")
    for opt in options:
        assert opt in out


def test_top_level_help_lists_every_subcommand(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0
    for cmd in SUBCOMMANDS:
        assert cmd.name in out


def test_no_subcommand_is_a_usage_error(capsys):
    code, _, err = run(capsys)
    assert_clean_error(code, err, "required")


# -------------------------------------------------------------------------- simulate
def test_simulate_writes_png_and_npz(capsys, tmp_path):
    png, npz = tmp_path / "drift.png", tmp_path / "drift.npz"
    code, out, err = run(
        capsys,
        "simulate",
        "--scenario",
        "paper-drift",
        *TINY,
        "--seed",
        "3",
        "--plot",
        str(png),
        "--save",
        str(npz),
    )
    assert code == 0, err
    for needle in (
        "paper-drift",
        "200",
        "mean final position",
        "horizontal spread",
        "resting on the seabed",
        "max",
        "densest final cell",
    ):
        assert needle in out
    data = png.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 0
    with np.load(npz, allow_pickle=False) as z:
        times = z["times_s"]
        n_times = times.shape[0]
        assert times[0] == 0.0 and times[-1] == pytest.approx(3600.0)
        assert n_times == 13  # every 5 min for an hour, both ends included
        assert z["positions"].shape == (n_times, 200, 3)
        assert z["velocities"].shape == (n_times, 200, 3)
        assert z["resting"].shape == (n_times, 200)
        assert z["resting"].dtype == bool
        assert int(z["seed"]) == 3
        assert json.loads(str(z["scenario"]))["name"] == "paper-drift"
        start = np.asarray(json.loads(str(z["scenario"]))["initial_position_m"])
        np.testing.assert_allclose(z["positions"][0], np.broadcast_to(start, (200, 3)))
    # atomic writes leave no temporary files
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drift.npz", "drift.png"]


def test_simulate_set_and_dt_overrides(capsys, tmp_path):
    npz = tmp_path / "o.npz"
    code, out, err = run(
        capsys,
        "simulate",
        "--scenario",
        "paper-neutral",
        *TINY,
        "--set",
        "grid_shape=[60,60]",
        "--set",
        "diffusivity_m2s=0.5",
        "--dt",
        "30",
        "--save",
        str(npz),
    )
    assert code == 0, err
    assert "integration step 30 s" in out
    with np.load(npz, allow_pickle=False) as z:
        sc = json.loads(str(z["scenario"]))
    assert sc["grid_shape"] == [60, 60]
    assert sc["diffusivity_m2s"] == 0.5
    assert sc["drift_dt_s"] == 30.0


def test_simulate_is_reproducible(capsys):
    first = run(capsys, "simulate", "--scenario", "paper-neutral", *TINY, "--seed", "7")
    second = run(capsys, "simulate", "--scenario", "paper-neutral", *TINY, "--seed", "7")
    assert first[0] == second[0] == 0
    assert first[1] == second[1]


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--particles", "0"], ["--particles", "0"]),
        (["--particles", "-5"], ["--particles"]),
        (["--hours", "0"], ["--hours"]),
        (["--hours", "nan"], ["--hours"]),
        (["--scenario", "no-such-preset"], ["no-such-preset", "presets are"]),
        (["--scenario", "/nonexistent/case.toml"], ["case.toml"]),
        (["--set", "diffusivity_m2s"], ["--set", "KEY=VALUE"]),
        (["--set", "grid_shape=[16,"], ["--set", "grid_shape=[16,"]),
        (["--set", "=3"], ["--set"]),
        (["--set", "no_such_field=1"], ["no_such_field"]),
        (["--set", "diffusivity_m2s=-1"], ["diffusivity_m2s", "allowed range"]),
        (["--plot", "/nonexistent/dir/x.png"], ["--plot", "does not exist"]),
        (["--plot", "out.notaformat"], ["--plot", "notaformat"]),
    ],
)
def test_simulate_bad_input_exits_2(capsys, argv, needles):
    code, out, err = run(
        capsys, "simulate", "--hours", "1", "--particles", "10", "--no-progress", *argv
    )
    assert_clean_error(code, err, *needles)
    assert "mean final position" not in out  # nothing ran


def test_library_value_error_format(capsys):
    code, _, err = run(capsys, "simulate", "--scenario", "nope", "--no-progress")
    assert_clean_error(code, err)
    assert err.startswith("subsearch: error: ")


def test_parse_override():
    assert parse_override("diffusivity_m2s=0.5") == ("diffusivity_m2s", 0.5)
    assert parse_override("grid_shape=[16, 16]") == ("grid_shape", [16, 16])
    assert parse_override("randomize=true") == ("randomize", True)
    assert parse_override('profile="ionian"') == ("profile", "ionian")
    assert parse_override("profile=ionian") == ("profile", "ionian")  # bare word: a string
    assert parse_override(" n_particles = 50 ") == ("n_particles", 50)


def test_output_times():
    np.testing.assert_allclose(output_times(3600.0), np.arange(13) * 300.0)
    t = output_times(1000.0, 300.0)
    np.testing.assert_allclose(t, [0, 300, 600, 900, 1000])
    np.testing.assert_allclose(output_times(100.0, 300.0), [0, 100])


# ------------------------------------------------------------------------- economics
def test_economics_prints_both_cer_columns(capsys):
    code, out, _ = run(capsys, "economics")
    assert code == 0
    sk150 = next(r for r in cost_benefit(None, "detection") if r.key == "sk150")
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("sk150"))
    assert f"{sk150.cer:.3f}" in line  # computed by eq 7-12 (1.798)
    assert "1.438" in line  # as printed in the paper
    assert "CER eq12" in out and "CER paper" in out


def test_economics_custom_catalog(capsys, tmp_path):
    src = tmp_path / "cat.toml"
    src.write_text(
        "".join(
            f'[equipment.{k}]\nname = "{k}"\nfunction = "detection"\npurchase_cost_usd = {c}\n'
            f"maintenance_cost_usd = 100\ndetection_range_m = {d}\nstability = 0.8\n"
            "feasibility = 0.8\nsensor = true\nsweep_width_m = 100\nspeed_ms = 1.5\n\n"
            for k, c, d in (("alpha", 1000, 100), ("beta", 2000, 300))
        )
    )
    code, out, err = run(capsys, "economics", "--catalog", str(src))
    if code != 0:  # the catalog schema belongs to sensors.py; show what it wants
        pytest.fail(err)
    assert "alpha" in out and "beta" in out


@pytest.mark.parametrize("content", [None, "this is = = not toml"])
def test_economics_bad_catalog_exits_2(capsys, tmp_path, content):
    path = tmp_path / "bad.toml"
    if content is not None:
        path.write_text(content)
    code, _, err = run(capsys, "economics", "--catalog", str(path))
    assert_clean_error(code, err, "bad.toml")


# ---------------------------------------------------------------------- console script
def test_console_script(tmp_path):
    exe = shutil.which("subsearch")
    if exe is None:  # not installed: run the same entry point through the interpreter
        cmd = [sys.executable, "-m", "train.cli"]
    else:
        cmd = [exe]
    ok = subprocess.run([*cmd, "economics"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert "1.438" in ok.stdout
    bad = subprocess.run(
        [*cmd, "simulate", "--particles", "0"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2
    assert re.search(r"--particles.*0", bad.stderr) and "Traceback" not in bad.stderr
