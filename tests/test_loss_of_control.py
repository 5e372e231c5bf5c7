"""Loss of control is a fault, never a success: the following-error window
stops the cell under control and `pmech run` says so (exit code 3, summary.json `result`);
the drives' deadline monitor stops them by themselves. Real processes, each its own domain."""

import json
import math
import signal
import time

import pytest

from tests.conftest import PAPER
from tests.rosutil import finish, new_domain, node_lines, pmech, start_node, stop

pytestmark = pytest.mark.cell


def test_a_following_error_stops_the_cell_and_the_run_fails(tmp_path):
    """Lockstep, so the place is the same every time: a 1 um window (the paper's tracking is
    1.55 um at its worst, on the first crossing) trips near the type-II crossing, where the
    auxiliary drives must carry the stop."""
    r = pmech(new_domain(), "run", "--config", str(PAPER), "--out", str(tmp_path),
              "--duration", "1.6", "--set", "supervisor.following_error_m=1e-6", "--quiet")
    assert r.returncode == 3, r.stderr + r.stdout
    assert r.stderr.count("pmech: error:") == 1 and "following error" in r.stderr
    assert "Traceback" not in r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["result"].startswith("stopped: controller_node: following error")
    by_node = {e["node"]: e for e in s["cell"]["stops"]}
    assert set(by_node) == {"controller_node", "supervisor_node"}
    assert by_node["supervisor_node"]["reason"].startswith("loss of control")
    sup, ctl = by_node["supervisor_node"], by_node["controller_node"]
    # typed records: the controller saw the cause, the supervisor carried the stop
    assert (ctl["cause"], ctl["carried"]) == ("following error", False)
    assert (sup["cause"], sup["stop"], sup["carried"]) == ("following error", "joint brake", True)
    assert sup["at_rest"] and 0 < sup["time_s"] < 1.0 and sup["distance_m"] < 0.1
    assert sup["peak_torque_nm"] <= 20.0  # the auxiliary drives' limit
    assert sup["lost_control"] and ctl["lost_control"]
    assert sup["step"] == ctl["step"]  # the request of the tripping step carried the flag
    # the same record is summary.json's own key
    assert s["stop"] == sup
    log = node_lines(tmp_path, "supervisor_node")
    assert "at rest at step" in log
    # the stop never exceeds a limit: every applied torque in the record is within it
    import numpy as np
    rows = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    cols = open(tmp_path / "timeseries.csv").readline().strip().split(",")
    c = {n: rows[:, i] for i, n in enumerate(cols)}
    assert np.max(np.abs(c["m1"])) <= 60.0 and np.max(np.abs(c["m1_aux"])) <= 20.0
    stopping = c["authority"] >= 4  # stop, hold
    assert stopping.any() and stopping[-1]
    first = int(np.argmax(stopping))
    assert abs(c["det_a"][first]) < 0.2  # near the crossing: the hard place for the stop
    held = c["authority"] == 5
    x, y = c["x"][held], c["y"][held]
    assert math.hypot(x.max() - x.min(), y.max() - y.min()) < 1e-4  # no drift while held


def test_missed_deadlines_make_the_drives_stop_by_themselves(tmp_path):
    """A running cell (realtime, 200 Hz) whose commander stops answering (SIGSTOP of the
    supervisor: no FAULT logic either): within a window the drives brake on their own
    encoders, come to rest and hold."""
    domain = new_domain()
    stats = tmp_path / "stats.json"
    common = ("--params-file", str(PAPER), "-p", "simulation.timing:=realtime", "-p",
              "simulation.rate_hz:=200.0", "-p", "simulation.duration_s:=6.0", "-p",
              "supervisor.following_error_m:=10.0")  # the window is not under test here
    procs = {n: start_node(domain, n, *common) for n in
             ("trajectory_node", "controller_node", "supervisor_node")}
    plant = start_node(domain, "plant_node", *common, "-p", "start_subscribers:=2", "-p",
                       f"stats_file:={stats}")
    try:
        time.sleep(4.0)  # started (1-2 s) and running
        procs["supervisor_node"].send_signal(signal.SIGSTOP)
        code, out = finish(plant, 60)
    finally:
        procs["supervisor_node"].send_signal(signal.SIGCONT)
        logs = {n: stop(p) for n, p in procs.items()}
    # what the other nodes warned of (a mechanism already held when the stop began: why)
    why = {n: [ln for ln in log.splitlines() if "WARN" in ln or "ERROR" in ln][:6]
           for n, log in logs.items()}
    assert code == 0, out
    s = json.loads(stats.read_text())["stop"]
    # the deadline monitor's share, or the stream stopped (older than the watchdog) first
    assert s is not None and s["cause"] == "deadline", s
    assert s["reason"].startswith(("deadline: ", "no command for ")), s
    assert s["at_rest_step"] is not None and s["time_s"] < 1.0, (s, why)
    assert s["distance_m"] < 0.1 and s["peak_torque_nm"] <= 60.0, (s, why)  # the main limit
    assert s["drift_m"] < 1e-4
    assert "STOP: " in out and "at rest at step" in out
    # A host too slow for four processes at 200 Hz never keeps the deadlines in the first
    # 2 s: the drives stop by themselves all the same (checked above), with that reason,
    # before the SIGSTOP and maybe from rest. So may a host that starved the controller
    # first: the supervisor's own stop (a named one, in its log) had brought the mechanism
    # to rest before the SIGSTOP. Otherwise the stop was the SIGSTOP's, mid-run.
    stopped_before = any("controlled stop from step" in ln for ln in why["supervisor_node"])
    if "never within" not in s["reason"] and not stopped_before:
        assert s["distance_m"] > 0, (s, why)


def test_a_deactivated_supervisor_is_not_a_lost_run(tmp_path):
    """The commanded stop (lifecycle deactivate) is a warning, not a loss of control."""
    from pmech_ros.bag.reader import stops_from_bag
    domain = new_domain()
    rec = start_node(domain, "recorder_node", "-p", f"output:={tmp_path / 'bag'}")
    sup = start_node(domain, "supervisor_node", "--params-file", str(PAPER))
    try:
        from pmech_ros.nodes.manager import Manager
        manager = Manager(domain_id=domain, names=("supervisor_node",))
        try:
            manager.wait_for(30.0)
            manager.transition("supervisor_node", 4, "deactivate")
            time.sleep(1.5)  # two diagnostics periods
        finally:
            manager.close()
    finally:
        out = stop(sup)
        stop(rec)
    assert "deactivated (lifecycle)" in out
    stops = stops_from_bag(tmp_path / "bag", 1000.0)
    assert [(e.node, e.cause, e.stop) for e in stops] == [
        ("supervisor_node", "deactivate", "joint brake")]
    assert stops[0].reason == "deactivated (lifecycle)"
    assert stops[0].lost_control is False  # a commanded stop


def test_a_killed_controller_leaves_the_drive_side_up_until_at_rest_and_the_run_fails(
        tmp_path):
    """`pmech run`, every node its own process, realtime: the controller SIGKILLed (by PID)
    mid-run. The drive side (supervisor, plant, recorder) stays up until the stop the policy
    names is reported at rest, the summary says what stopped the mechanism and that the
    controller died, and the run exits 3. Nothing here depends on the host's speed: the stop
    may be the supervisor's brake or, on a host too slow for its watchdog, the drives' own."""
    import subprocess
    import sys

    from tests.conftest import ROOT
    from tests.rosutil import ros_env, wait_for
    out = tmp_path / "run"
    cell = subprocess.Popen(
        [sys.executable, "-m", "pmech_ros.cli.main", "run", "--config", str(PAPER), "--out",
         str(out), "--processes", "separate", "--mode", "realtime", "--rate", "250",
         "--duration", "60", "--quiet", "--set", "supervisor.following_error_m=10.0", "--set",
         "supervisor.max_late_fraction=1.0"], cwd=ROOT, env=ros_env(new_domain()),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        log = out / "logs" / "plant_node.log"
        assert wait_for(lambda: log.exists() and "progress " in log.read_text(), 90)
        pids = json.loads((out / "pids.json").read_text())
        import os
        os.kill(pids["controller_node"], signal.SIGKILL)  # by PID: the one this run started
        _, err = cell.communicate(timeout=90)
    finally:
        if cell.poll() is None:
            cell.send_signal(signal.SIGINT)
            cell.communicate(timeout=30)
    assert cell.returncode == 3, err
    assert "controller_node died" in err and "Traceback" not in err, err
    s = json.loads((out / "summary.json").read_text())
    assert "controller_node died (exit code -9)" in s["cell"]["ended"], s["cell"]["ended"]
    stop_ = s["stop"]
    # the kill's stop; or, on a host so loaded that the trajectory's horizon ran dry before
    # the kill, the controller's path stop that had already stopped the mechanism
    assert (stop_["node"], stop_["cause"]) in {("supervisor_node", "controller lost"),
                                               ("plant_node", "deadline"),
                                               ("controller_node", "trajectory lost")}, stop_
    assert stop_["at_rest"] and stop_["drift_m"] <= 1e-4, stop_
    assert s["result"] == f"stopped: {stop_['node']}: {stop_['reason']}"
