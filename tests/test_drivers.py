"""A drive driver in place of plant_node: `pmech check-driver` against the
template (every check passes) and against drivers broken on purpose (each is named by the
check it fails), and `pmech run --driver topic` against the template, also when the driver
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
# the external layout's runs and the template's check, at a rate this suite's hosts hold:
# on a host 4x slower than the one BENCHMARKS.md measured (a closed-loop step 253 us, not
# 60), the cell at 1 kHz gave no command to 65 % of the steps, and a run that its
# following-error window stopped after 0.75 s had none on time. 1 kHz against the driver
# is `pmech bench driver`'s to measure
EXTERNAL_HZ = 250.0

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


def check(domain, *extra):
    r = pmech(domain, "check-driver", "--config", CONFIG, "--json", *extra, timeout=60)
    doc = json.loads(r.stdout)
    return r, {c["name"]: c for c in doc["checks"]}


def test_the_template_driver_passes_every_check():
    """Started unconfigured, as a cell starts a driver: the check brings it up for itself
    and puts it back after."""
    domain = new_domain()
    # at the rate the external layout's tests run (EXTERNAL_HZ): at 1 kHz on a host 4x
    # slower than BENCHMARKS.md's, a quiet suite's round trip failed (most commands missed
    # their step even when answered at once: the machine's, not the template's)
    driver = start_driver(domain, *AT_REST, "-p", "autostart:=false", "-p",
                          f"simulation.rate_hz:={EXTERNAL_HZ}")
    try:
        r, checks = check(domain, "--set", f"simulation.rate_hz={EXTERNAL_HZ}")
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
    # within the watchdog (50 ms) and two of the driver's periods (it checks once a period),
    # braking: the template's own stop (the stop policy's deadline row), not torque-free
    assert checks["stale command"]["figures"]["stopped after s"] < 0.05 + 2 / EXTERNAL_HZ
    assert checks["stale command"]["figures"]["stop"] == "braking"


def test_a_driver_found_active_late_is_neither_brought_up_nor_put_back(monkeypatch):
    """Its states were slow to come (a busy machine), so the check asked its lifecycle state:
    active. Then nothing is brought up, and nothing is put back after the check (it was put
    back as it was found, 'active', by a deactivate). A lifecycle service seen only after
    seconds (beside CPU hogs: not within 2 s) is still waited for."""
    from pmech_ros.core.params import load_file
    from pmech_ros.drivers import checker as checker_mod
    from pmech_ros.nodes import manager as manager_mod
    seen = {"first": None, "transitions": []}

    class Service:
        def service_is_ready(self):
            seen["first"] = seen["first"] or time.monotonic()
            return time.monotonic() - seen["first"] > 3.0  # seen after 3 s

    class FakeManager:
        def __init__(self, namespace, rate_hz, names):
            self.change = {n: Service() for n in names}

        def state(self, name):
            return self.state_now

        def transition(self, name, transition_id, label):
            seen["transitions"].append(label)
            self.state_now = "active"

    monkeypatch.setattr(manager_mod, "Manager", FakeManager)
    c = checker_mod.Checker(load_file(CONFIG), domain_id=new_domain())
    try:
        FakeManager.state_now = "active"
        asked = time.monotonic()
        assert c.bring_up("drive_driver") is None and time.monotonic() - asked > 3.0
        c.put_back()
        assert seen["transitions"] == [] and getattr(c, "restore", None) is None
        FakeManager.state_now = "unconfigured"  # the template, started for a cell
        assert c.bring_up("drive_driver") == "drive_driver was unconfigured: brought up " \
            "for the check"
        assert seen["transitions"] == ["configure", "activate"]
    finally:
        c.manager = None
        c.restore = None
        c.close()


@pytest.mark.parametrize("kind, failing, said", [
    ("wrong_order", "units and ranges", "q1 is what is named phi1"),
    ("wrong_units", "units and ranges", "in degrees"),
    ("wall_stamps", "stamp convention", "wall clock"),
    ("reliable_only", "QoS", "drive_command subscribed reliable"),
    ("late", "effort echo", "late: "),
    ("holds_stale", "stale command", "a stale torque is held"),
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
    excused = {failing, "round-trip latency"}
    if checks["round-trip latency"]["status"] != "pass" and kind != "late":
        # commands that reach a driver a period late are applied a period late: beside a CPU
        # hog on a slow host the echo said so of the right-timed 'wrong_order' driver (73 %)
        excused.add("effort echo")
    others = {n for n, c in checks.items() if c["status"] == "fail"} - excused
    assert not others, {n: checks[n]["summary"] for n in others}


def run_external(domain, out, *extra, driver_kind=None, rate=EXTERNAL_HZ):
    driver = start_driver(domain, "-p", "simulation.timing:=realtime", "-p",
                          "autostart:=false", "-p", f"simulation.rate_hz:={rate}",
                          kind=driver_kind)
    try:
        assert wait_for(lambda: True, 0.5)
        r = pmech(domain, "run", "--config", CONFIG, "--mode", "realtime", "--driver",
                  "topic", "--rate", str(rate), "--out", str(out), "--quiet", *extra,
                  timeout=120)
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
    assert "--driver topic at normal scheduling" in r.stderr  # the advice: FIFO
    # the loop's own topics are taken here only (nodes/intra.py): no DDS copy comes back
    container = (tmp_path / "run" / "logs" / "loop_container.log").read_text()
    assert "no DDS subscription: /reference_horizon, /torque_request" in container, container
    if s["result"] == "ok":
        assert r.returncode == 0, r.stderr
        # a step whose command was missed (realtime) has no complete record: the deadline
        # monitor allows up to half of a window late or missed
        assert cell["steps_recorded"] >= 0.5 * cell["steps_expected"], cell
        assert s["max_tracking_error_m"] < 1e-4
        assert s["stop"]["reason"] == "job done"
    else:  # which named stop comes first is the host's timing: the deadline monitor, or the
        # following-error window when the loop process stalled and the mechanism coasted
        assert r.returncode == 3, r.stderr
        assert s["result"].startswith(("stopped: ", "lost control: ")), s["result"]
        assert f"the run did not end as planned: {s['result']}" in r.stderr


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
    if not any("effort echo" in x["reason"] for x in stops):
        # the following-error window came first: a command a period late is 4 ms late at
        # 250 Hz, and it stopped one fresh-clone run at step 296, before the deadline monitor had
        # judged its first 2 s. (With the window off, 4 ms late lost control: handovers
        # flapping, requests of 385 N m; the monitor then stopped it, at step 409)
        assert first["node"] == "controller_node" and "following error" in first["reason"], \
            stops


def test_the_driver_brakes_to_rest_when_the_loop_process_is_killed(tmp_path):
    """Peer death with a drive driver: the cell's loop process SIGKILLed at a random time (3
    times here; tests/repeat.py for more): the driver's watchdog drops the commands within 3
    watchdog periods of the last one, its own brake takes the mechanism to rest and holds
    it (never torque-free while it moves, never above a limit), and the record holds the
    commands up to the kill."""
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
                                 CONFIG, "--mode", "realtime", "--driver", "topic", "--out",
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
            # the drives' own stop to rest, waited for (a host's speed changes when)
            rested = wait_for(lambda log=log: "at rest at step" in log.read_text(), 30)
        finally:
            stop(cell)
            stop(driver)
        s = json.loads(stats.read_text())
        # in the mechanism's time: no command's torque on it past 3 watchdog periods after
        # the last command. (Fast DDS blocked the driver's publish for 1-2 s after such a
        # kill now and then: its periods are then taken late, each with its own step's
        # watchdog; docs/drivers.md)
        last = s["last_command_step"]
        assert s["last_command_torque_step"] - last <= 3 * watchdog_steps, s
        # every watchdog event began the brake within 3 watchdog periods of its own last
        # command: the kill's, and any earlier one of a starved cell whose commands came
        # back; the kill's ends at rest
        for event in s["watchdog"]:
            assert 0 < event["brake_step"] - event["last_command_step"] \
                <= 3 * watchdog_steps, s
        if rested:
            assert s["rest_step"] >= s["watchdog"][-1]["brake_step"], s
        else:  # only a driver thread that Fast DDS blocked for good after the kill (seen
            # once): it took no period since, and a real drive's fieldbus watchdog answers
            assert s["rest_step"] is None and s["steps"] <= last + 4 * watchdog_steps + 100, s
        assert all(a <= lim for a, lim in zip(s["peak_torque_nm"], limits, strict=True)), s
        sent = {step_of_ns(cdr.stamp_ns(d), p.simulation.rate_hz)
                for _, _, _, d in iter_raw(out / "bag", {"/drive_command"})}
        # the bag closed whole, with the commands it had before the kill (how many of the
        # last ones died with their writer, in its history or the recorder's socket, is
        # the host's speed: `pmech bench kill` measures the record's completeness)
        assert sent and min(sent) <= last, (sorted(sent)[:3], last)


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 400.0, 1000.0])
def test_a_missed_command_does_not_end_a_drive_driver_run_as_stalled(rate_hz):
    """The launcher ends a drive driver's run when the record stands still; the record stands
    at a step whose command was missed until the recorder passes the gap (its Frontier), so
    the launcher must wait longer than that at every rate (a 400 Hz cell was ended as
    'the drive driver's joint_states stopped' 2.5 s after its first miss)."""
    from pmech_ros.cli.run import driver_stall_s
    from pmech_ros.nodes.recorder_node import Frontier
    frontier = Frontier()
    frontier.add(0)
    k = 2  # step 1's command never came
    while frontier.k < 1:
        frontier.add(k)
        k += 1
    passed_after_s = (k - 2) / rate_hz
    assert frontier.k >= 2 and frontier.skipped == 1
    assert driver_stall_s(rate_hz) > passed_after_s + 0.5
