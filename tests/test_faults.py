"""Faults injected into real processes on loopback (each test its own domain): the drives
stay safe and nothing recorded is lost."""

import json
import math
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from pmech_ros.interfaces.contract import TOPICS
from pmech_ros.nodes.common import joint_state, stamp_of
from pmech_ros.nodes.qos import JOB_QOS, LOOP_QOS
from tests.conftest import PAPER, ROOT
from tests.rosutil import (MONITORS_OFF_ROS, MONITORS_OFF_SET, new_domain, node_lines, node_log,
                           ros_env, start_node, stop, wait_for)

LIMIT = 60.0
RATE_HZ = 500.0
WATCHDOG_S = 0.2
DETECTION_S = WATCHDOG_S + 0.15  # the watchdog, its 5 ms timer and scheduling on a busy machine
NODES = ("trajectory_node", "controller_node", "supervisor_node", "plant_node")


class Probe:
    """A test node that listens to the cell (and can publish into it), spun in a thread."""

    def __init__(self, domain):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("fault_probe", context=self.context)
        self.log = {"drive_command": [], "joint_states": [], "diag": [], "output_point": [],
                    "torque_request": [], "request_stamps": [], "stops": [], "positions": {}}
        n = self.node
        n.create_subscription(JointState, "/drive_command",
                              lambda m: self.log["drive_command"].append(self.entry(m)), 1000)
        n.create_subscription(JointState, "/joint_states", self.on_state, 1000)
        n.create_subscription(DiagnosticArray, "/stops",
                              lambda m: self.log["stops"].append(m), JOB_QOS)
        n.create_subscription(JointState, "/torque_request",
                              lambda m: (self.log["torque_request"].append(time.monotonic()),
                                         self.log["request_stamps"].append(self.entry(m)[1])),
                              1000)
        n.create_subscription(PointStamped, "/output_point",
                              lambda m: self.log["output_point"].append(
                                  (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                   m.point.x, m.point.y)), 1000)
        n.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: self.log["diag"].append(m), 100)
        from rclpy.executors import SingleThreadedExecutor
        self.ex = SingleThreadedExecutor(context=self.context)
        self.ex.add_node(n)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def on_state(self, m):
        e = self.entry(m)
        self.log["joint_states"].append(e)
        self.log["positions"][round(e[1] * RATE_HZ)] = (list(m.position), e[2])

    def stops(self):
        """The cell's typed stop reports so far, the last of each stop (core/cell.py)."""
        from rclpy.serialization import serialize_message

        from pmech_ros.interfaces.layouts import StopReport
        last = {}
        for m in list(self.log["stops"]):
            r = StopReport.decode(serialize_message(m), RATE_HZ).record
            last[(r.node, r.decided_step)] = r
        return sorted(last.values(), key=lambda r: r.step)

    @staticmethod
    def entry(m):
        """(receive time, plant time of the stamp, efforts)."""
        return (time.monotonic(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                list(m.effort))

    def plant_time(self, wall):
        """The plant time at a wall instant: realtime stamps advance with the wall clock, and
        the least-lagged sample gives the offset (this probe may lag under load)."""
        offset = min(t - st for t, st, _ in list(self.log["joint_states"]))
        return wall - offset

    def _spin(self):
        while self.running:
            self.ex.spin_once(timeout_sec=0.02)

    def close(self):
        self.running = False
        self.thread.join(5)
        self.ex.shutdown(timeout_sec=5)
        if not self.thread.is_alive():  # (else destroy would wait for the spinning thread)
            self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def trigger(self, service, timeout=20.0):
        """Call a std_srvs/Trigger service: (success, message)."""
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=timeout), service
        future = client.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.02)  # the probe's own thread spins the node
        assert future.done(), service
        return future.result().success, future.result().message

    def diag_values(self, key):
        """Every value reported under ``key`` on /diagnostics so far."""
        return [kv.value for m in list(self.log["diag"]) for st in m.status for kv in st.values
                if kv.key == key]

    def rejected(self):
        """Largest rejected-message counter per (node, topic) seen on /diagnostics."""
        out = {}
        for m in list(self.log["diag"]):
            for st in m.status:
                for kv in st.values:
                    if kv.key.startswith("rejected "):
                        key = (st.name, kv.key[len("rejected "):])
                        out[key] = max(out.get(key, 0), int(kv.value))
        return out


@pytest.fixture
def cell():
    """The four nodes started one by one (realtime, long duration), plus a probe."""
    domain = new_domain()
    probe = Probe(domain)
    # 500 Hz: at 1 kHz five Python processes saturate both cores of this machine (see
    # BENCHMARKS.md) and commands arrive late; the safety behaviour is the same
    # watchdog 0.2 s: these tests check the wiring of the safety decisions (their logic and
    # timing are unit-tested in test_safety.py); beside a CPU hog a 5-process realtime cell
    # stalls past 50 ms now and then, which is a (correct) FAULT but not the fault under test
    args = ["--params-file", str(PAPER), "-p", "simulation.timing:=realtime",
            "-p", "simulation.duration_s:=60.0", "-p", f"simulation.rate_hz:={RATE_HZ}",
            "-p", f"supervisor.watchdog_s:={WATCHDOG_S}", *MONITORS_OFF_ROS]
    procs = {n: start_node(domain, n, *args, *(["-p", "start_subscribers:=3"]
                                                if n == "plant_node" else []))
             for n in NODES}
    try:
        assert wait_for(lambda: len(probe.log["drive_command"]) > 500
                        and len(probe.log["joint_states"]) > 500, 30), "the cell did not run"
        yield domain, procs, probe, args
    finally:
        for p in procs.values():
            stop(p)
        probe.close()


def sigkill(procs, name):
    """SIGKILL one node of the cell (by PID) and wait for it; the wall time it was sent."""
    procs[name].send_signal(signal.SIGKILL)
    sent = time.monotonic()
    procs[name].wait(5)
    return sent


def quiet(probe, window=0.5):
    """A condition: no loop message reached the probe for ``window`` s (it has drained)."""
    seen = {"n": -1, "since": time.monotonic()}

    def check():
        n = sum(len(probe.log[k]) for k in ("joint_states", "drive_command", "torque_request"))
        if n != seen["n"]:
            seen["n"], seen["since"] = n, time.monotonic()
        return time.monotonic() - seen["since"] >= window
    return check


def zero(e):
    return all(abs(x) == 0.0 for x in e)


def braked_to_rest(probe, stop):
    """What holds however slow the host: the stop came to rest; from its first braked step to
    rest the drives took energy out (each state's effort is what was applied during the step
    that led to it: its work is effort times the change of angle; a command a period or two
    old, as realtime applies it, may push a joint whose rate just crossed zero: a trace of
    what was taken); after rest the output point stays within 0.1 mm; never a torque above
    the limit."""
    assert stop.at_rest and stop.stop == "joint brake", stop
    pos = probe.log["positions"]
    pairs = [(pos[k], pos[k + 1]) for k in range(stop.step, stop.at_rest_step)
             if k in pos and k + 1 in pos]
    work = [sum(e * (b - a) for e, a, b in zip(after[1], before[0], after[0], strict=True))
            for before, after in pairs]
    taken = -sum(w for w in work if w < 0)
    # (a quarter, not `pmech bench kill`'s 1 %: a loaded host applies commands several
    # periods old, and a figure of the host's speed is no verdict here)
    # (the probe takes the states best effort: a short stop on a loaded host may leave it
    # no two consecutive ones to judge; the rest and the hold below are judged anyway)
    assert sum(w for w in work if w > 0) <= 0.25 * taken, (max(work, default=None), taken)
    rest_t = stop.at_rest_step / RATE_HZ
    assert wait_for(lambda: any(st > rest_t + 0.5 for st, _, _ in probe.log["output_point"]),
                    20)
    held = [(x, y) for st, x, y in list(probe.log["output_point"]) if st >= rest_t]
    x0 = held[0]
    assert max(math.dist(x0, p) for p in held) <= 1e-4
    efforts = [e for st, (_, e) in pos.items() if st >= stop.step]
    assert max(abs(x) for e in efforts for x in e) <= LIMIT


def carried(probe, since_step):
    """The first stop decided from ``since_step`` on that carried the mechanism, once at
    rest; or None if there is none but the cell had already stopped before (a loaded host:
    the trajectory's horizon ran dry, the deadline), which must be a named stop at rest."""
    def at_rest():
        return [r for r in probe.stops() if r.carried and r.at_rest]

    def after():
        return [r for r in at_rest() if (r.step if r.decided_step is None
                                         else r.decided_step) >= since_step]
    if wait_for(lambda: after(), 15):
        return after()[0]
    before = at_rest()
    assert before and all(r.at_rest for r in probe.stops() if r.carried), probe.stops()
    assert before[0].lost_control and before[0].reason, before[0]
    print(json.dumps({"stopped before the kill": before[0].as_dict()}))
    return None


def test_controller_killed_the_supervisor_brakes_to_rest_and_holds(cell):
    """A lost controller is the supervisor's joint brake (core/cell.py's policy), never
    torque-free while moving: it comes to rest and holds, and a re-arm is refused while no
    requests come. A host too slow to keep the drives' command stream (the supervisor late
    past the watchdog) gets the drives' own stop instead: the same brake, named so."""
    domain, procs, probe, args = cell
    time.sleep(0.5)
    k_kill = round(probe.plant_time(sigkill(procs, "controller_node")) * RATE_HZ)
    stop_ = carried(probe, k_kill - 5)
    if stop_ is None:
        return
    assert (stop_.node, stop_.cause) in {("supervisor_node", "controller lost"),
                                         ("plant_node", "deadline")}, stop_
    assert stop_.lost_control and stop_.reason, stop_
    braked_to_rest(probe, stop_)
    ok, why = probe.trigger("/supervisor_node/rearm")
    if stop_.node == "supervisor_node":
        assert not ok and why == "re-arm refused: requests not fresh", why
    print(json.dumps({"fault": "controller SIGKILL", "stop": stop_.as_dict()}))


def test_realtime_loop_subscriptions_take_the_newest_not_every_sample(cell):
    """In realtime a late command is held over (zero-order hold), so the loop subscribers are
    best effort: a reliable one would stall every later sample behind a lost one until its
    repair (about 100 ms measured). The publishers stay reliable for the recorder. The
    reference horizon is sent 50-100 ms ahead: its subscription stays reliable (a repair
    delays nobody, a lost horizon would be a stop)."""
    domain, procs, probe, args = cell

    def horizon():
        return [i for i in probe.node.get_subscriptions_info_by_topic("/reference_horizon")
                if i.node_name == "controller_node"]
    # (the graph may name an endpoint a while after the cell runs, as for the topics below)
    assert wait_for(lambda: horizon(), 10), horizon()
    assert [i.qos_profile.reliability.name for i in horizon()] == ["RELIABLE"], horizon()
    for topic in ("/joint_states", "/torque_request", "/drive_command"):
        want = set(TOPICS[topic[1:]].subscribers)

        def subs(topic=topic, want=want):
            return [i for i in probe.node.get_subscriptions_info_by_topic(topic)
                    if i.node_name in want]
        assert wait_for(lambda want=want: {i.node_name for i in subs()} == want, 10), \
            (topic, subs())
        assert all(i.qos_profile.reliability.name == "BEST_EFFORT" for i in subs()), \
            [(i.node_name, i.qos_profile.reliability.name) for i in subs()]
        pubs = probe.node.get_publishers_info_by_topic(topic)
        assert pubs and all(i.qos_profile.reliability.name == "RELIABLE" for i in pubs), topic


def test_trajectory_killed_the_controller_stops_along_the_path_then_holds(cell):
    """Losing the trajectory: the controller brakes along the path and holds there (at rest
    within 0.1 mm), its typed stop report says so. If the loop itself stalls past the
    watchdog meanwhile (a realtime cell on an overloaded machine), the supervisor's or the
    drives' joint brake carries the stop instead: a named stop all the same, at rest."""
    domain, procs, probe, args = cell
    # kill where the motion is slow and the main drives hold authority (y = 0.7 sin t near
    # its top, between the crossings at 0.775 s and 2.366 s)
    period = 2 * math.pi
    assert wait_for(lambda: 1.3 <= max(st for _, st, _ in list(probe.log["joint_states"]))
                    % period <= 1.9, 3 * period)
    k_kill = round(probe.plant_time(sigkill(procs, "trajectory_node")) * RATE_HZ)
    stop_ = carried(probe, k_kill - 5)
    if stop_ is None:
        return
    assert stop_.lost_control, stop_
    if stop_.node != "controller_node":  # the loop stalled past the watchdog: the brake
        assert (stop_.node, stop_.cause) in {("supervisor_node", "controller lost"),
                                             ("plant_node", "deadline")}, stop_
        braked_to_rest(probe, stop_)
        return
    assert (stop_.cause, stop_.stop) == ("trajectory lost", "path stop"), stop_
    rest_t = stop_.at_rest_step / RATE_HZ
    assert wait_for(lambda: any(st > rest_t + 1.0 for st, _, _ in probe.log["output_point"]),
                    20)
    pts = [(x, y) for st, x, y in list(probe.log["output_point"]) if rest_t <= st]
    assert max(math.dist(pts[0], p) for p in pts) < 1e-4  # at rest, not running away
    torques = [e for _, st, e in list(probe.log["drive_command"]) if st >= stop_.step / RATE_HZ]
    assert torques and max(abs(x) for e in torques for x in e) <= LIMIT
    # diagnostics come at 2 Hz and the probe may lag: reported within a few seconds
    assert wait_for(lambda: "controlled stop: braking, then holding" in
                    probe.diag_values("reference"), 10), probe.diag_values("reference")[-5:]


def test_plant_killed_controller_and_supervisor_stop_commanding(cell):
    domain, procs, probe, args = cell
    sigkill(procs, "plant_node")
    time.sleep(1.0)
    assert wait_for(quiet(probe), 20), "messages kept coming after the plant died"
    # plant time: nothing commanded after the plant's last step. The probe may miss the very
    # last state (the plant died sending it), but the controller requests step k only on
    # state k: its requests show that the plant published it
    last_state = max([st for _, st, _ in probe.log["joint_states"]]
                     + probe.log["request_stamps"])
    late = [st for _, st, _ in probe.log["drive_command"] if st > last_state]
    assert late == []
    # nor requested: every request is for a step the plant published (and none came any
    # more: quiet above)
    assert all(st <= last_state for st in probe.log["request_stamps"])
    assert wait_for(lambda: any("stale" in v for v in probe.diag_values("plant")), 10), \
        probe.diag_values("plant")[-5:]


def test_supervisor_killed_the_drives_stop_by_themselves(cell):
    """No command stream (the supervisor lost): the drives' own quick stop, each on its own
    encoder (the joint brake), then a hold; never torque-free while moving."""
    domain, procs, probe, args = cell
    time.sleep(0.5)
    k_kill = round(probe.plant_time(sigkill(procs, "supervisor_node")) * RATE_HZ)
    stop_ = carried(probe, k_kill - 5)
    if stop_ is None:
        return
    assert (stop_.node, stop_.cause) == ("plant_node", "deadline"), stop_
    assert stop_.reason.startswith("no command for "), stop_
    braked_to_rest(probe, stop_)
    print(json.dumps({"fault": "supervisor SIGKILL", "stop": stop_.as_dict()}))


def test_second_publisher_on_drive_command_faults_instead_of_mixing(cell):
    """A second commander on drive_command: the plant and the supervisor go to FAULT, and no
    rogue torque ever reaches the drives (its commands carry old stamps and 50 N m)."""
    domain, procs, probe, args = cell
    rogue = probe.node.create_publisher(JointState, "/drive_command", LOOP_QOS)
    rogue_effort = [50.0, 50.0, 10.0, 10.0]

    def said():
        return [st.message for m in list(probe.log["diag"]) for st in m.status]

    def faulted():
        return any("publishers on drive_command" in s or "second publisher" in s
                   for s in said())
    k = 0
    end = time.monotonic() + 15  # until the graph shows the rogue (slow on a busy machine)
    while time.monotonic() < end and not faulted():
        rogue.publish(joint_state(("q1", "q2", "phi1", "phi2"), stamp_of(k * 1_000_000), (),
                                  (), rogue_effort))
        k += 1
        time.sleep(0.002)
    assert faulted(), said()[-5:]
    # from the FAULT on (plant time, after the plant's own watchdog), torque-free; the probe
    # may lag on a busy machine: wait until it has 100 states past that
    settle = probe.plant_time(time.monotonic()) + WATCHDOG_S + 0.01
    wait_for(lambda: sum(st > settle for _, st, _ in list(probe.log["joint_states"])) > 100,
             20)
    states = list(probe.log["joint_states"])
    assert not any(e == rogue_effort for _, _, e in states)  # never mixed in
    applied = [e for _, st, e in states if st > settle]
    assert applied, {n: (p.poll(), stop(p)[-1500:]) for n, p in procs.items()
                     if p.poll() is not None}
    assert all(zero(e) for e in applied), applied[-3:]


BAD = {
    "nan": dict(position=[math.nan] * 4, velocity=[0.0] * 4),
    "inf": dict(position=[0.1] * 4, velocity=[math.inf] * 4),
    "short": dict(position=[0.1] * 3, velocity=[0.0] * 4),
    "unknown": dict(names=("q1", "q2", "phi1", "bogus"), position=[0.1] * 4, velocity=[0.0] * 4),
    "missing": dict(names=("q1", "q2", "phi1"), position=[0.1] * 3, velocity=[0.0] * 3),
    "empty": dict(names=(), position=[], velocity=[]),
    "future": dict(position=[1.0, 2.0, 0.8, 0.8], velocity=[0.0] * 4, stamp_s=1e6),
    "backwards": dict(position=[1.16, 1.98, 0.82, 0.82], velocity=[0.0] * 4, stamp_s=0.0),
    "outside": dict(position=[1.16, 1.98, 0.82, 0.82], velocity=[0.0] * 4, xy=(5.0, 5.0)),
}


def test_bad_input_is_rejected_counted_and_never_reaches_the_drives(cell):
    domain, procs, probe, args = cell
    n = probe.node
    pubs = {t: n.create_publisher(JointState, f"/{t}", LOOP_QOS)
            for t in ("joint_states", "reference", "torque_request")}
    path_pub = n.create_publisher(String, "/path", JOB_QOS)
    names4 = ("q1", "q2", "phi1", "phi2")
    start = time.monotonic()
    # a flood at 10x the loop rate, every class into every loop topic
    for i in range(3000):
        kind = list(BAD)[i % len(BAD)]
        spec = BAD[kind]
        for topic, pub in pubs.items():
            names = spec.get("names", names4)
            extra = 2 if topic != "joint_states" else 0
            xy = list(spec.get("xy", (0.1, 0.1)))
            msg = joint_state(names + (("x", "y") if extra and len(names) == 4 else ()),
                              stamp_of(int(spec.get("stamp_s", 0.0) * 1e9)),
                              spec["position"] + (xy if extra and len(names) == 4 else []),
                              spec["velocity"] + [0.0] * (extra if len(names) == 4 else 0),
                              [0.0] * (len(names) + (extra if len(names) == 4 else 0)))
            pub.publish(msg)
        if i % 300 == 0:
            path_pub.publish(String(data="L 5.0 5.0"))  # far outside the workspace
        time.sleep(0.0001)
    time.sleep(1.5)
    for name, p in procs.items():
        assert p.poll() is None, (name, stop(p)[-3000:])  # every node stays up
    efforts = [x for t, _, e in probe.log["drive_command"] if t > start for x in e]
    assert efforts and all(math.isfinite(x) and abs(x) <= LIMIT for x in efforts)
    applied = [x for t, _, e in probe.log["joint_states"] if t > start for x in e]
    assert all(math.isfinite(x) and abs(x) <= LIMIT for x in applied)
    rej = probe.rejected()
    topics = {topic for (_, topic) in rej}
    assert {"joint_states", "reference", "torque_request", "path"} <= topics, rej
    assert len(probe.log["joint_states"]) > 500  # the plant kept publishing through it


def test_launcher_ctrl_c_ends_every_node_and_finalises_the_bag(tmp_path):
    domain = new_domain()
    out = tmp_path / "run"
    # started with SIGINT ignored, as a background job of a script inherits it (the suite
    # itself ran so under `nohup ... &`: the launcher then ignored the signal and ran all 30 s)
    proc = subprocess.Popen([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                             str(PAPER), "--out", str(out), "--mode", "realtime", "--duration",
                             "30", "--quiet", *MONITORS_OFF_SET], cwd=ROOT, env=ros_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert wait_for(lambda: (out / "bag").exists() and (out / "pids.json").exists(), 30)
    log = node_log(out, "plant_node")  # running: the launcher's manager activated it
    assert wait_for(lambda: log.exists() and "activate: done" in log.read_text(), 60)
    time.sleep(2.5)
    pids = json.loads((out / "pids.json").read_text())
    proc.send_signal(signal.SIGINT)
    import os
    try:
        proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGUSR1)  # the launcher prints its threads' stacks
        time.sleep(1.0)
        proc.kill()
        _, err = proc.communicate(timeout=30)
        for pid in pids.values():  # a hung cell must not outlive the test
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        raise AssertionError(f"the launcher did not end within 60 s of SIGINT:\n{err}\n"
                             f"{log.read_text()[-1500:]}") from None
    for name, pid in pids.items():
        try:
            os.kill(pid, 0)
            alive = True
        except ProcessLookupError:
            alive = False
        assert not alive, name
    from rosbags.highlevel import AnyReader
    meta = (out / "bag" / "metadata.yaml").read_text()
    import yaml
    info = yaml.safe_load(meta)["rosbag2_bagfile_information"]
    with AnyReader([out / "bag"]) as reader:
        counted = sum(1 for _ in reader.messages())
    assert counted == info["message_count"] > 1000


def test_lockstep_with_a_stalled_recorder_loses_nothing(tmp_path):
    """SIGSTOP the recorder for 1.5 s in a lockstep run (longer than the publishers' 1000-step
    history lasts at full speed): the bag is complete. The plant is held either by its
    back-pressure on recorder/progress (recorder_waits) or, beside a CPU hog, by a publish
    into the stopped recorder's full shared-memory port; what is promised is the bag."""
    import os
    domain = new_domain()
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                             str(PAPER), "--out", str(out), "--duration", "4", "--quiet"],
                            cwd=ROOT, env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert wait_for(lambda: (out / "pids.json").exists(), 30)
    pid = json.loads((out / "pids.json").read_text())["recorder_node"]
    log = node_log(out, "plant_node")
    assert wait_for(lambda: log.exists() and "progress" in log.read_text(), 30)  # running
    os.kill(pid, signal.SIGSTOP)
    time.sleep(1.5)
    os.kill(pid, signal.SIGCONT)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        # a hung cell must not outlive the test (one did, and slowed every later run):
        # SIGINT makes the launcher end its children by PID
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        raise AssertionError(f"the lockstep cell hung after the recorder's stall:\n{err}\n"
                             f"{log.read_text()[-1500:]}\n"
                             f"{(out / 'logs' / 'recorder_node.log').read_text()[-3000:]}"
                             ) from None
    assert proc.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    cell = summary["cell"]
    assert cell["steps_recorded"] == cell["steps_expected"] == 4001, (
        cell, log.read_text()[-1500:], (out / "logs" / "recorder_node.log").read_text()[-3000:])
    print(json.dumps({"stalled recorder": {"recorder_waits": cell["plant"]["recorder_waits"],
                                           "loop_wall_s": cell["plant"]["loop_wall_s"]}}))


def test_a_realtime_run_that_ends_as_planned_ends_without_a_fault(tmp_path):
    """The loop's last step is the run's end, not a stale controller: no FAULT in the log
    (the plant drains 0.2 s before it exits, longer than the 50 ms watchdog)."""
    # 200 Hz and a 0.2 s watchdog: what is under test is the end of the run (its rule is
    # unit-tested in test_safety.py); a 1 kHz 5-process realtime cell beside a CPU hog
    # stalls past 50 ms now and then, which is a correct FAULT but not this one
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                        str(PAPER), "--out", str(out), "--mode", "realtime", "--duration", "1.0",
                        "--rate", "200", "--set", f"supervisor.watchdog_s={WATCHDOG_S}",
                        "--quiet", *MONITORS_OFF_SET], cwd=ROOT, env=ros_env(new_domain()),
                       capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    log = node_lines(out, "supervisor_node")
    assert "run complete" in log and "FAULT" not in log, log
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cell"]["supervisor_faults"] == []


@pytest.fixture
def in_process():
    """(context, nodes) for nodes built in this process. Afterwards: what they deferred goes
    out while their publishers live, and the nodes are destroyed (the process's
    intra-process state is then put back as it was: conftest)."""
    from pmech_ros.nodes.intra import STEP_END
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain())
    nodes: list = []
    yield context, nodes
    STEP_END.flush()
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=context)


def realtime_controller(in_process, rate_hz, seen):
    """A realtime ControllerNode in this process; each request it publishes is handed to
    ``seen`` (its CDR bytes) and then published."""
    from pmech_ros.nodes.controller_node import ControllerNode
    context, nodes = in_process
    args = ["--ros-args", "--params-file", str(PAPER), "-p", "simulation.timing:=realtime",
            "-p", f"simulation.rate_hz:={rate_hz}"]
    controller = ControllerNode(context=context, cli_args=args, use_global_arguments=False)
    nodes.append(controller)
    publish = controller.pub.publish
    controller.pub.publish = lambda data: (seen(data), publish(data))
    return controller


def test_lockstep_held_back_at_its_last_step_still_ends_with_every_step_recorded(in_process):
    """The plant one step before the end, with the recorder more than the back-pressure's
    lag behind: the last state is held, and goes out once the recorder has caught up; the
    run then ends when the record has it. (The end waited for a record of a state never
    sent: 10 s, then a bag without the last step; found in a two-cell run whose /clock
    repair held the recorder's progress.)"""
    from std_msgs.msg import Int64

    from pmech_ros.nodes.plant_node import RECORDER_MAX_LAG, PlantNode
    context, nodes = in_process
    plant = PlantNode(context=context, cli_args=[
        "--ros-args", "--params-file", str(PAPER), "-p", "simulation.duration_s:=0.6",
        "-p", "wait_for_recorder:=true", "-p", "autostart:=false"],
        use_global_arguments=False)
    nodes.append(plant)
    assert plant.trigger_configure().name == "SUCCESS"
    assert plant.trigger_activate().name == "SUCCESS"
    sent = []
    publish = plant.publish_state
    plant.publish_state = lambda: (sent.append(plant.k), publish())
    n = plant.n_steps
    plant.started, plant.started_at = True, time.monotonic()
    plant.k, plant.follow_recorder = n - 1, True
    plant.on_recorder_progress(Int64(data=n - 2 - RECORDER_MAX_LAG))
    plant.advance((0.0, 0.0, 0.0, 0.0))  # step n: too far ahead of the record
    assert plant.k == n and sent == [] and plant.state_held
    plant.on_recorder_progress(Int64(data=n - 10))  # caught up: step n goes out
    assert sent == [n] and not plant.state_held and not plant.finished
    plant.advance((0.0, 0.0, 0.0, 0.0))  # its command: the end waits for its record
    assert not plant.finished and plant.waiting_for_recorder
    plant.on_recorder_progress(Int64(data=n))
    assert plant.finished


def test_a_composed_controller_has_the_first_horizon_before_the_run(in_process):
    """The trajectory node's preroll: with the controller in this process, the whole first
    horizon goes to it before any joint state (sent at the first state, its 100 points held
    that step's command ~3 ms; a run lost steps 1-7). Alone, it sends nothing yet (a
    controller elsewhere would not get it: its subscription is volatile)."""
    from pmech_ros.core import trajectory as traj
    from pmech_ros.core.scalar import Model
    from pmech_ros.nodes.controller_node import ControllerNode
    from pmech_ros.nodes.trajectory_node import TrajectoryNode
    context, nodes = in_process
    args = ["--ros-args", "--params-file", str(PAPER), "-p", "simulation.timing:=realtime"]
    trajectory = TrajectoryNode(context=context, cli_args=args, use_global_arguments=False)
    nodes.append(trajectory)
    trajectory.preroll()
    assert trajectory.stream.sent == -1  # no controller here: nothing yet
    controller = ControllerNode(context=context, cli_args=args, use_global_arguments=False)
    nodes.append(controller)
    trajectory.preroll()
    assert trajectory.stream.sent == trajectory.stream.horizon == 100
    assert sorted(controller.refs) == list(range(101)) and controller.streamed
    want = traj.reference(Model(controller.params), traj.from_params(controller.params),
                          0.05)
    assert controller.refs[50].x == pytest.approx(want.x, abs=1e-12)
    assert controller.refs[50].q_ddot == pytest.approx(want.q_ddot, rel=1e-9)
    trajectory.preroll()  # once only
    assert trajectory.stream.sent == 100 and trajectory.preroll_timer.is_canceled()


def test_a_horizon_that_reaches_nobody_is_sent_again(in_process):
    """Before the trajectory node's publisher has matched a controller (the plant may start
    stepping first), a horizon would be lost for good (the controller's subscription is
    volatile): not counted as sent, the next state sends it, from its own step."""
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import JointTrajectory

    from pmech_ros.interfaces.layouts import JointStates
    from pmech_ros.nodes.intra import STEP_END
    from pmech_ros.nodes.qos import LOOP_SUB_QOS
    from pmech_ros.nodes.trajectory_node import TrajectoryNode
    context, nodes = in_process
    args = ["--ros-args", "--params-file", str(PAPER), "-p", "simulation.timing:=realtime"]
    trajectory = TrajectoryNode(context=context, cli_args=args, use_global_arguments=False)
    nodes.append(trajectory)
    zero = (0.0, 0.0)
    trajectory.on_state(JointStates(3, zero, zero, zero, zero).encode(1000.0))
    assert trajectory.stream.sent == -1
    listener = Node("horizon_listener", context=context)
    nodes.append(listener)
    got: list = []
    listener.create_subscription(JointTrajectory, "reference_horizon", got.append, LOOP_SUB_QOS)
    assert wait_for(lambda: trajectory.pub.get_subscription_count() > 0, 10.0)
    trajectory.on_state(JointStates(4, zero, zero, zero, zero).encode(1000.0))
    assert trajectory.stream.sent == 4 + trajectory.stream.horizon  # from the state's own step
    STEP_END.flush()
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    try:
        assert wait_for(lambda: executor.spin_once(timeout_sec=0.05) or bool(got), 10.0)
    finally:
        executor.shutdown()
    assert got[0].header.stamp.nanosec == 4_000_000 and len(got[0].points) == 101


def test_a_late_first_horizon_starts_the_run_at_the_present_step(in_process):
    """Separate processes, realtime: the plant starts stepping while discovery between the
    trajectory and controller nodes is still under way, so their first horizon comes late
    (its writer's first match is repaired ~120 ms on) and in a burst. The controller then
    answers the present step, not the backlog; the states that waited are dropped; and its
    watchdog neither stops on them nor from a reference never tracked (it latched a stop
    from one a horizon ahead, ~100 mm off, before the run had begun)."""
    from pmech_ros.core import trajectory as traj
    from pmech_ros.core.scalar import Model
    from pmech_ros.interfaces import cdr
    from pmech_ros.interfaces.layouts import JointStates, ReferenceHorizon
    dt = 0.005
    answered: list[int] = []
    controller = realtime_controller(in_process, 1.0 / dt, lambda data: answered.append(
        round(cdr.stamp_ns(data) * 1e-9 / dt)))
    model, law = Model(controller.params), traj.from_params(controller.params)
    rest = traj.reference(model, law, 0.0)  # the mechanism at its start, at rest

    def state(k):
        controller.on_state(cdr.decode(JointStates(k, rest.q, (0.0, 0.0), rest.phi,
                                                   (0.0, 0.0)).encode(200.0)))

    def horizon(first, last):
        controller.on_horizon(ReferenceHorizon(first, tuple(
            traj.reference(model, law, k * dt) for k in range(first, last + 1))).encode(200.0))

    for k in range(2, 31):
        state(k)  # no reference yet: they wait
    assert answered == [] and sorted(controller.states) == list(range(2, 31))
    for k in controller.state_wait:
        controller.state_wait[k] -= 1.0  # they have waited far past the watchdog
    controller.watchdog()
    assert controller.holding is None and answered == []  # nothing tracked: no stop
    horizon(6, 26)  # the burst's first message
    assert answered == [26] and sorted(controller.states) == [27, 28, 29, 30]
    for k in controller.state_wait:
        controller.state_wait[k] -= 1.0
    controller.watchdog()  # between two messages of the burst: the trajectory lives
    assert controller.holding is None and answered == [26]
    horizon(27, 46)
    assert answered == [26, 30] and controller.states == {}
    state(31)
    assert answered == [26, 30, 31] and controller.holding is None
    controller.last_ref_wall -= 1.0  # now the trajectory node has gone quiet
    state(47)  # past the horizon: it ran dry; the stop starts from the last step tracked
    assert controller.holding is not None
    assert controller.holding.t == pytest.approx(31 * dt) and answered[-1] == 47


def test_a_stop_that_comes_late_brakes_from_where_the_path_went(in_process):
    """~/stop while steps after the last one tracked went uncommanded (the controller's
    process stalled: on a slow host its first log line, the stop's, took ~70 ms, 14 steps at
    200 Hz; the drives held their torque and the mechanism went on along the path). The
    braking begins at the first step it commands, from where the path went, at its speed:
    from the last step tracked, that step's request was 115 N m (the supervisor handed the
    stop to the auxiliary drives), and the stop's law was broken in the lifecycle test."""
    from std_srvs.srv import Trigger

    from pmech_ros.core import trajectory as traj
    from pmech_ros.core.scalar import Model
    from pmech_ros.interfaces import cdr
    from pmech_ros.interfaces.layouts import JointStates, ReferenceHorizon, TorqueRequest
    rate, dt = 200.0, 0.005
    requests: dict[int, TorqueRequest] = {}

    def take(data):
        r = TorqueRequest.decode(cdr.decode(data), rate)
        requests[r.k] = r
    controller = realtime_controller(in_process, rate, take)
    model, law = Model(controller.params), traj.from_params(controller.params)

    def state(k):  # the mechanism on the path
        r = traj.reference(model, law, k * dt)
        controller.on_state(cdr.decode(JointStates(k, r.q, r.q_dot, r.phi, r.phi_dot)
                                       .encode(rate)))

    controller.on_horizon(ReferenceHorizon(0, tuple(
        traj.reference(model, law, k * dt) for k in range(0, 101))).encode(rate))
    for k in range(0, 41):
        state(k)
    tracking = max(abs(m) for r in requests.values() for m in r.requests.main)
    answer = controller.on_stop(None, Trigger.Response())
    assert answer.success and "at t = 0.2 s" in answer.message, answer.message
    state(54)  # 13 steps were never commanded
    braking = controller.refs.get(54) or traj.reference(model, controller.path_stop.law,
                                                        54 * dt)
    decel = float(controller.params.supervisor.stop_deceleration_m_s2)
    went = traj.reference(model, law, 53 * dt)  # where the path went, a step before
    # (the path's own deceleration went on, from 0.14 m/s^2: the held torque's, to 2 mm/s)
    speed = math.hypot(*went.x_dot)
    assert math.hypot(*braking.x_dot) == pytest.approx(speed - decel * dt, abs=2e-3)
    assert math.dist(braking.x, went.x) == pytest.approx(speed * dt - 0.5 * decel * dt * dt,
                                                         abs=1e-4)
    assert abs(braking.x[0]) < 1e-9  # along the path: the line x = 0
    # what the drives are asked for: the braking's feed-forward and a small error, no jump
    # (the error: the first braked step is already a step into the braking, decel * dt
    # slower than the state, which gamma1 turns into a few N m)
    late = max(abs(m) for m in requests[54].requests.main)
    feed_forward = controller.core.feed_forward_peak(braking)  # the braking's own
    assert tracking < 1.0 and late < feed_forward + 5.0, (late, feed_forward)  # was 108 N m
    for k in range(55, 60):
        state(k)  # (the mechanism stays on the path here, within 1 mm of the braking)
    assert controller.path_stop.law.t0 == pytest.approx(53 * dt)  # the same law: no re-anchoring
