"""The pmech command line as a user meets it: real subprocesses, JSON keys, one-line errors."""

import ast
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import PAPER, ROOT


def pmech(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def test_ik_json_keys_and_values():
    out = json.loads(pmech("ik", "--config", str(PAPER), "--mode", "out-out", "--point", "0",
                           "0.3", "--json").stdout)
    assert set(out) >= {"q", "det_a", "det_b"}
    # closed form: |A - D| = 0.5 = l1 = l2, so the elbow opens pi/3 off the line D -> A
    assert out["q"][0] == pytest.approx(math.atan2(0.3, 0.4) + math.pi / 3, abs=1e-12)
    assert out["q"][0] == pytest.approx(3.141592653589793 - out["q"][1])


def test_fk_json_round_trip():
    ik = json.loads(pmech("ik", "--point", "0.1", "0.35", "--mode", "in-out", "--json").stdout)
    fk = json.loads(pmech("fk", "--q", *map(str, ik["q"]), "--assembly", str(ik["assembly"]),
                          "--json").stdout)
    assert fk["point"] == pytest.approx([0.1, 0.35], abs=1e-12)


def test_accuracy_table_and_json():
    r = pmech("accuracy", "--config", str(PAPER), "--point", "0", "0.3", "--tolerance", "1e-4")
    for word in ("l1_left", "q_offset_right", "worst case", "RSS", "Monte Carlo"):
        assert word in r.stdout
    data = json.loads(pmech("accuracy", "--point", "0", "0.3", "--json", "--samples",
                            "1000").stdout)
    assert len(data["parameters"]) == 10 and data["monte_carlo"]["samples"] == 1000


@pytest.mark.parametrize("args, words", [
    (["ik", "--point", "0", "1.5"], ["unreachable", "(0, 1.5)"]),
    (["fk", "--q", "3.14", "0"], ["no assembly"]),
    (["ik", "--point", "0", "0.3", "--set", "dynamics.mas=3"], ["unknown config key"]),
    (["ik", "--point", "0", "0.3", "--config", "nope.yaml"], ["nope.yaml"]),
])
def test_user_errors_are_one_line_with_exit_2(args, words):
    r = pmech(*args, check=False)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    for w in words:
        assert w in r.stderr


def test_simulate_writes_summary_and_csv_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "run"
    r = pmech("simulate", "--config", str(PAPER), "--out", str(out), "--duration", "0.5",
              "--quiet", "--json")
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(r.stdout) == summary  # --json: one document, the summary
    human = pmech("simulate", "--out", str(out), "--duration", "0.5", "--quiet", "--force")
    assert human.stdout.startswith("simulate: out-out, handover, 1000 Hz, 0.500 s (500 steps)")
    assert f"max {summary['max_tracking_error_m'] * 1e6:.3g} um" in human.stdout
    for key in ("working_mode", "strategy", "rate_hz", "duration_s", "torque_limit_nm",
                "max_tracking_error_m", "rms_tracking_error_m", "peak_main_torque_nm",
                "peak_aux_torque_nm", "handovers", "singular_crossings"):
        assert key in summary
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "x_ref", "y_ref"] and "authority" in header
    assert len((out / "timeseries.csv").read_text().splitlines()) == 502
    again = pmech("simulate", "--out", str(out), "--duration", "0.5", check=False)
    assert again.returncode == 2 and "--force" in again.stderr


def test_simulate_plot_and_analyze_make_figures(tmp_path):
    pmech("simulate", "--out", str(tmp_path), "--duration", "1.0", "--plot", "--quiet")
    for name in ("fig3_main_torques.png", "fig4_aux_torques.png", "tracking_error.png",
                 "run.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    pmech("analyze", "--out", str(tmp_path), "--grid", "80")
    assert (tmp_path / "maps.png").read_bytes()[:4] == b"\x89PNG"


def test_core_never_imports_rclpy():
    for path in (ROOT / "pmech_ros" / "core").glob("*.py"):
        tree = ast.parse(path.read_text())
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not any(n.split(".")[0] in ("rclpy", "sensor_msgs", "mcap", "rosbags")
                       for n in names), path


def test_colcon_builds_the_ament_python_package(tmp_path):
    """The package stays a valid ament_python package: colcon builds it, and the node
    executables land where `ros2 run pmech_ros <node>` looks for them."""
    colcon = Path(sys.executable).parent / "colcon"
    assert colcon.exists(), "colcon-common-extensions is part of requirements.txt"
    src = tmp_path / "src" / "pmech_ros"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "out", "build",
                                                              "install", "log", "bags"))
    r = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    lib = tmp_path / "install" / "pmech_ros" / "lib" / "pmech_ros"
    for exe in ("trajectory_node", "controller_node", "supervisor_node", "plant_node",
                "recorder_node", "pmech"):
        assert (lib / exe).exists(), exe
    share = tmp_path / "install" / "pmech_ros" / "share" / "pmech_ros"
    assert (share / "package.xml").exists() and (share / "config" / "paper.yaml").exists()
    assert (share / "config" / "jobs" / "bracket.nc").exists()  # the sample jobs too
