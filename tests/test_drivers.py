"""A drive driver in place of plant_node (issue 16): `pmech check-driver` against the
template (every check passes) and against drivers broken on purpose (each is named by the
check it fails), and `pmech run --driver external` against the template, also when the driver
is too slow. Real processes, each test its own domain."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT
from tests.rosutil import MONITORS_OFF_SET, new_domain, pmech, ros_env, stop, wait_for

CONFIG = str(ROOT / "config" / "paper.yaml")
# a mechanism nobody commands yet stands still (simulation.start_at_rest)
AT_REST = ("-p", "simulation.timing:=realtime", "-p", "simulation.start_at_rest:=true")


def start_driver(domain, *ros_args, kind=None, log=None):
    """The template (or a broken one, ``kind``); its output to ``log`` if given."""
    cmd = [sys.executable, str(ROOT / "tests" / "broken_drivers.py"), kind] if kind else \
        [sys.executable, "-m", "pmech_ros.drivers.driver_node"]
    return subprocess.Popen([*cmd, "--ros-args", "--params-file", CONFIG, *ros_args],
                            cwd=ROOT, env=ros_env(domain),
                            stdout=subprocess.PIPE if log is None else open(log, "w"),
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def check(domain):
    r = pmech(domain, "check-driver", "--config", CONFIG, "--json", timeout=60)
    doc = json.loads(r.stdout)
    return r, {c["name"]: c for c in doc["checks"]}


def test_the_template_driver_passes_every_check():
    """Started unconfigured, as a cell starts a driver: the check brings it up for itself
    and puts it back after."""
    domain = new_domain()
    driver = start_driver(domain, *AT_REST, "-p", "autostart:=false")
    try:
        r, checks = check(domain)
    finally:
        log = stop(driver)
    assert r.returncode == 0, (r.stdout, r.stderr, log)
    # the round trip is the machine's as much as the driver's: beside a CPU hog (or this
    # suite's other tests) it may only warn; every other check passes
    assert checks.pop("round-trip latency")["status"] in ("pass", "warn")
    stamps = checks.pop("stamp convention")  # a driver's timer may skip steps when busy
    assert stamps["status"] in ("pass", "warn") and stamps["figures"]["backwards"] == 0
    assert all(c["status"] == "pass" for c in checks.values()), checks
    assert set(checks) == {"lifecycle", "QoS", "joint names and order", "units and ranges",
                           "zero command", "effort echo", "stale command", "rearm"}
    assert "was unconfigured: brought up" in checks["lifecycle"]["summary"]
    assert "cleaned up: silent" in log.split("activate: done")[-1], log  # put back
    assert checks["effort echo"]["figures"]["echo / command"] == pytest.approx(1.0, abs=0.02)
    assert checks["rearm"]["figures"]["answer"]["message"] == "not in FAULT: nothing to re-arm"
    assert checks["stale command"]["figures"]["torque-free after s"] < 0.05 + 0.004


@pytest.mark.parametrize("kind, failing, said", [
    ("wrong_order", "units and ranges", "q1 is what is named phi1"),
    ("wrong_units", "units and ranges", "in degrees"),
    ("wall_stamps", "stamp convention", "wall clock"),
    ("reliable_only", "QoS", "drive_command subscribed reliable"),
    ("late", "effort echo", "late: "),
])
def test_a_broken_driver_is_named_by_its_check(kind, failing, said):
    domain = new_domain()
    driver = start_driver(domain, *AT_REST, kind=kind)
    try:
        r, checks = check(domain)
    finally:
        log = stop(driver)
    assert r.returncode == 3, (r.stdout, r.stderr, log)  # LostControl: a failed check
    assert checks[failing]["status"] == "fail", checks[failing]
    assert said in checks[failing]["summary"], checks[failing]
    # and only what is broken fails (a late driver also fails its round trip)
    # (the round trip is the machine's too: beside a CPU hog it may fail for any driver)
    others = {n for n, c in checks.items() if c["status"] == "fail"} - {failing,
                                                                        "round-trip latency"}
    assert not others, {n: checks[n]["summary"] for n in others}


def run_external(domain, out, *extra, driver_kind=None):
    driver = start_driver(domain, "-p", "simulation.timing:=realtime", "-p",
                          "autostart:=false", kind=driver_kind)
    try:
        assert wait_for(lambda: True, 0.5)
        r = pmech(domain, "run", "--config", CONFIG, "--mode", "realtime", "--driver",
                  "external", "--out", str(out), "--quiet", *extra, timeout=120)
        log = stop(driver)
    finally:
        stop(driver)
    return r, log, json.loads((out / "summary.json").read_text())


def test_the_cell_runs_against_an_external_driver(tmp_path):
    """Ended by the record's last step, summarised from the encoders; the driver is left
    unconfigured (ready for the next job). On a loaded machine the driver's echo may show
    the deadline missed: then the run says so (a stop with its reason), never silently."""
    domain = new_domain()
    r, log, s = run_external(domain, tmp_path / "run")
    cell = s["cell"]
    assert cell["driver"]["output_point"] == "estimated from the encoders"
    assert cell["layout"] == "composed" and "plant" not in cell
    echo = cell["driver"]["echo"]
    assert echo["on time"] > 0 and echo["unmatched"] == 0, echo
    assert "deactivated (drives torque-free) and cleaned up" in r.stderr, r.stderr
    assert "drives enabled at step 0" in log, log
    assert "--driver external at normal scheduling" in r.stderr  # the advice: FIFO
    if s["result"] == "ok":
        assert r.returncode == 0, r.stderr
        # a step whose command was missed (realtime) has no complete record: the deadline
        # monitor allows up to half of a window late or missed
        assert cell["steps_recorded"] >= 0.5 * cell["steps_expected"], cell
        assert s["max_tracking_error_m"] < 1e-4
        assert s["stop"]["reason"] == "job done"
    else:
        assert r.returncode == 3 and s["result"].startswith("stopped: "), s["result"]


def test_a_driver_too_slow_is_stopped_by_the_deadline_monitor(tmp_path):
    """Every command applied a period late (the 'late' driver): the supervisor sees it in the
    effort echo, and the job stops under control with that reason. (The loop pinned here:
    the cell then says where a driver on this host belongs.)"""
    import os
    domain = new_domain()
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    pinned = ("--loop-cpus", str(cpus[-1])) if len(cpus) >= 2 else ()
    r, log, s = run_external(domain, tmp_path / "run", *pinned, driver_kind="late")
    assert r.returncode == 3, r.stderr
    if pinned:
        rest = ",".join(map(str, cpus[:-1]))
        assert f"a drive driver on this host belongs on CPU {rest} (its cpu_affinity" \
            in r.stderr, r.stderr
    stops = s["cell"]["stops"]
    first = next(x for x in stops if x["lost_control"])
    assert first["node"] in ("supervisor_node", "controller_node"), stops
    echo = s["cell"]["driver"]["echo"]
    assert echo["late"] > 10 * echo["on time"], echo
    assert any("effort echo" in x["reason"] for x in stops), stops


def test_the_driver_goes_torque_free_when_the_loop_process_is_killed(tmp_path):
    """Issue 12's peer death with a drive driver: the cell's loop process SIGKILLed at a
    random time (3 times here; tests/repeat.py for more): the driver's watchdog takes the
    torque away within 3 watchdog periods of its last command, never above a limit, and the
    record holds the commands up to the kill."""
    from pmech_ros.bag.reader import iter_raw
    from pmech_ros.core import params as P
    from pmech_ros.interfaces import cdr
    from pmech_ros.interfaces.stamps import step_of_ns
    p = P.load_file(CONFIG)
    watchdog_steps = int(round(p.supervisor.watchdog_s * p.simulation.rate_hz))
    limits = [p.supervisor.torque_limit_nm] * 2 + [p.supervisor.aux_torque_limit_nm] * 2
    rng = random.Random(new_domain())
    for i in range(3):
        domain = new_domain()
        stats, out, log = tmp_path / f"driver{i}.json", tmp_path / f"run{i}", tmp_path / f"d{i}"
        driver = start_driver(domain, "-p", "simulation.timing:=realtime", "-p",
                              "autostart:=false", "-p", f"stats_file:={stats}", log=log)
        # the first run with the loop on a CPU of its own (pinned), the others as by default
        cpus = os.sched_getaffinity(0)
        pinned = ["--loop-cpus", str(max(cpus))] if i == 0 and len(cpus) >= 2 else []
        cell = subprocess.Popen([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                                 CONFIG, "--mode", "realtime", "--driver", "external", "--out",
                                 str(out), "--quiet", *MONITORS_OFF_SET, *pinned], cwd=ROOT,
                                env=ros_env(domain), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            assert wait_for(lambda log=log: "drives enabled at step 0" in log.read_text(), 60), \
                log.read_text()
            time.sleep(rng.uniform(0.2, 2.0))
            pids = json.loads((out / "pids.json").read_text())
            if pinned:  # the loop's process on the last CPU, the recorder on the others
                assert os.sched_getaffinity(pids["loop_container"]) == {max(cpus)}
                assert os.sched_getaffinity(pids["recorder_node"]) == cpus - {max(cpus)}
            else:  # normal scheduling: not pinned by default
                assert os.sched_getaffinity(pids["loop_container"]) == cpus
            os.kill(pids["loop_container"], signal.SIGKILL)  # by PID: the one we started
            _, err = cell.communicate(timeout=60)
            assert cell.returncode == 2 and "loop_container died" in err, err
            time.sleep(3 * p.supervisor.watchdog_s)
        finally:
            stop(cell)
            stop(driver)
        s = json.loads(stats.read_text())
        # in the mechanism's time: no torque on it past 3 watchdog periods after the last
        # command. (Fast DDS blocked the driver's publish for 1-2 s after such a kill now
        # and then, and once for good: its periods are then taken late, each with its own
        # step's watchdog, or not at all; README, Drive drivers)
        last = s["last_command_step"]
        assert s["last_torque_step"] - last <= 3 * watchdog_steps, s
        if s["watchdog"]:  # (none when its thread stayed blocked to the end)
            event = s["watchdog"][0]
            assert event["last_command_step"] == last, s
            assert 0 < event["torque_free_step"] - last <= 3 * watchdog_steps, s
        assert all(a <= lim for a, lim in zip(s["peak_torque_nm"], limits, strict=True)), s
        sent = {step_of_ns(cdr.stamp_ns(d), p.simulation.rate_hz)
                for _, _, _, d in iter_raw(out / "bag", {"/drive_command"})}
        # the last commands before the kill may have died with it, in its writer's history
        assert max(sent) >= last - 10, (max(sent), last)
