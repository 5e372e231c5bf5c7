"""Two hosts: a laser cell runs its controller PC apart from its drive PC. The cell split
across two network namespaces this test creates, joined by a veth pair with addresses only
inside them: the controller side (trajectory, controller and supervisor composed in one
loop_container, and the recorder) and the drive side (the plant, as the drive driver).
Fast DDS over UDP with static peers and no multicast (the link's multicast is off, and
not one multicast packet may cross it). Needs root (CI has it); otherwise skipped, saying so.

- lockstep: the record equals the offline loop's, bit for bit;
- realtime: the latency over the link (printed);
- the link cut for 200 ms and for good: the drive side stops by itself (deadline monitor,
  then hold) within its watchdog and window, never above a limit, and the controller
  side's bag holds every message its recorder received.
"""

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from tests.conftest import PAPER, ROOT
from tests.rosutil import new_domain, ros_env, stop, wait_for

pytestmark = pytest.mark.cell

ADDRESSES = ("10.231.77.1", "10.231.77.2")  # controller PC, drive PC: inside the namespaces
LIMITS = (60.0, 20.0)  # paper.yaml: main, auxiliary drives (N m)


def _ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@pytest.fixture()
def hosts():
    if os.geteuid() != 0:
        pytest.skip("two hosts need network namespaces: run as root (CI does)")
    if shutil.which("ip") is None:
        pytest.skip("two hosts need iproute2's `ip`")
    tag = f"{os.getpid() % 100000}"
    ns = (f"pmech_ctl{tag}", f"pmech_drv{tag}")
    veth = (f"pmc{tag}", f"pmd{tag}")
    try:
        for n in ns:
            _ip("netns", "add", n)
            _ip("-n", n, "link", "set", "lo", "up")
        _ip("link", "add", veth[0], "netns", ns[0], "type", "veth", "peer", "name", veth[1],
            "netns", ns[1])
        for n, v, a in zip(ns, veth, ADDRESSES, strict=True):
            _ip("-n", n, "addr", "add", f"{a}/30", "dev", v)
            _ip("-n", n, "link", "set", v, "multicast", "off")  # static peers only
            _ip("-n", n, "link", "set", v, "up")
        # a cell started at once on a fresh link did not discover itself now and then (1 in
        # 2 here): wait until both ends report UP, then a moment more
        assert wait_for(lambda: all(_operstate(n, v) == "UP" for n, v in zip(ns, veth,
                                                                             strict=True)), 10)
        time.sleep(2.0)
        yield ns, veth
    except subprocess.CalledProcessError as e:
        pytest.skip(f"network namespaces not available here: {e.stderr.strip()}")
    finally:
        for n in ns:  # deleting a namespace deletes its end of the pair, and so the pair
            subprocess.run(["ip", "netns", "del", n], capture_output=True, timeout=10)


def _operstate(ns, veth):
    out = subprocess.run(["ip", "-n", ns, "-j", "link", "show", veth], check=True,
                         capture_output=True, text=True, timeout=10).stdout
    return json.loads(out)[0].get("operstate")


def side_env(domain, peer):
    """The one case where LOCALHOST cannot apply: with it on both sides the drive side saw
    the controller side but not back, so the plant never started. SUBNET with the other
    host as a static peer, over a veth pair whose multicast is off (the fixture): discovery
    and data go by unicast UDP to the peer only, and the test checks that not one multicast
    packet crossed the link. UDP only: both namespaces share /dev/shm, and with Fast DDS's
    shared-memory transport on, the controller side took the drive side for a local peer
    and never matched it when the drive side started last."""
    env = ros_env(domain)
    env.update(ROS_STATIC_PEERS=peer, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    return env


def multicast_packets(ns, veth):
    out = subprocess.run(["ip", "-n", ns, "-s", "-j", "link", "show", veth], check=True,
                         capture_output=True, text=True, timeout=10).stdout
    return int(json.loads(out)[0]["stats64"]["rx"]["multicast"])


def start(ns, env, log, *argv):
    """A process in namespace ``ns`` (`ip netns exec` execs it: the PID is the process's)."""
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *argv], cwd=ROOT,
                            env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def run_split(hosts, out, timing, duration, during=None, rate_hz=1000.0):
    """The cell split over the two hosts; ``during(procs)`` runs while it does. Returns the
    plant's statistics and the processes' logs."""
    (ns_ctl, ns_drv), _ = hosts
    domain = new_domain()
    out.mkdir()
    common = ["--ros-args", "--params-file", str(PAPER), "-p", f"simulation.timing:={timing}",
              "-p", f"simulation.duration_s:={duration}", "-p",
              f"simulation.rate_hz:={rate_hz!r}"]
    ctl, drv = side_env(domain, ADDRESSES[1]), side_env(domain, ADDRESSES[0])
    procs = {
        "recorder": start(ns_ctl, ctl, out / "recorder.log", "-m",
                          "pmech_ros.nodes.recorder_node", *common, "-p",
                          f"output:={out / 'bag'}"),
        "controller PC": start(ns_ctl, ctl, out / "controller_pc.log", "-m",
                               "pmech_ros.nodes.loop_container", "trajectory_node",
                               "controller_node", "supervisor_node", *common),
        "drive PC": start(ns_drv, drv, out / "drive_pc.log", "-m", "pmech_ros.nodes.plant_node",
                          # joint_states' DDS readers: the recorder's, and the controller
                          # PC's trajectory and controller (in realtime one between them: a
                          # process without the plant takes its input once, nodes/intra.py)
                          *common, "-p", f"start_subscribers:={2 if timing == 'realtime' else 3}",
                          "-p", "wait_for_recorder:=true",
                          "-p", f"stats_file:={out / 'plant_stats.json'}"),
    }
    logs = {n: out / f"{f}.log" for n, f in (("recorder", "recorder"), ("controller PC",
                                                                        "controller_pc"),
                                             ("drive PC", "drive_pc"))}
    try:
        if during is not None:
            during(procs, logs)
        procs["drive PC"].wait(duration * 3 + 60)
    except subprocess.TimeoutExpired:
        raise AssertionError("the drive side did not finish:\n" + "\n".join(
            f"{n}: {p.read_text(errors='replace')[-1500:]}" for n, p in logs.items())) from None
    finally:
        for name in ("controller PC", "recorder"):
            stop(procs[name])
        stop(procs["drive PC"])
    text = {n: p.read_text(errors="replace") for n, p in logs.items()}
    assert procs["drive PC"].returncode == 0, text["drive PC"][-3000:]
    assert [multicast_packets(n, v) for n, v in zip(*hosts, strict=True)] == [0, 0]
    return json.loads((out / "plant_stats.json").read_text()), text


def test_lockstep_across_two_hosts_equals_the_offline_loop_bit_for_bit(hosts, tmp_path):
    from pmech_ros.bag.reader import series_from_bag
    stats, logs = run_split(hosts, tmp_path / "run", "lockstep", 0.5)
    p = P.override(P.load_file(PAPER), **{"simulation.duration_s": 0.5})
    rows, counts = series_from_bag(tmp_path / "run" / "bag", p)
    _, offline = sim.simulate(p)
    assert rows.shape == offline.shape, (counts, logs["recorder"][-1500:])
    assert np.array_equal(rows, offline)  # bit for bit: the same floats, every column
    print(json.dumps({"two hosts, lockstep": {"steps_per_s": round(stats["steps_per_s"]),
                                              "latency_ms": stats["latency_ms"]}}))


def test_realtime_across_two_hosts_and_the_link_cut(hosts, tmp_path):
    """Realtime over the veth link: its latency; then the link cut for 200 ms, and a second
    run with it cut for good. Each time the drive side stops by itself (its deadline
    monitor: every drive damps its own joint, then holds) and never exceeds a limit; the
    controller side's recorder keeps every message it got. At 100 Hz: at 1 kHz the link's
    round trip (three Python processes' worth of hops, p50 0.7-6 ms here) made the monitor
    stop the drives before the cut, which is right, but not the case under test; at 250 Hz
    it did so too on a host 3.5x slower than usual (`pmech bench simulate`: a closed-loop
    step of 205 us, not 60). A run whose drive side stopped before the cut (commands still
    coming: late ones) is made once more."""
    (ns_ctl, ns_drv), veth = hosts
    figures = {}
    rate = 100.0
    from pmech_ros.bag.reader import iter_raw
    from pmech_ros.interfaces import cdr
    from pmech_ros.interfaces.stamps import step_of_ns
    for cut_s in (0.2, None):
        for attempt in range(2):
            out = tmp_path / (("cut_200ms" if cut_s else "cut_for_good") + f"_{attempt}")

            def cut(procs, logs, cut_s=cut_s):
                assert wait_for(lambda: "progress" in logs["drive PC"].read_text(
                    errors="replace"), 60), logs["drive PC"].read_text(errors="replace")[-2000:]
                time.sleep(1.5)  # 1.5 s of running over the link
                _ip("-n", ns_drv, "link", "set", veth[1], "down")
                if cut_s is not None:
                    time.sleep(cut_s)
                    _ip("-n", ns_drv, "link", "set", veth[1], "up")
            stats, logs = run_split(hosts, out, "realtime", 5.0, cut, rate)
            stop = stats["stop"]
            # the drives' own stop (core/cell.py's deadline row): the stream stopped, or the
            # share of late commands tripped first
            assert stop is not None and stop["cause"] == "deadline", (stats,
                                                                     logs["drive PC"][-2000:])
            assert stop["reason"].startswith(("deadline", "no command for ")), stop
            # the last command the controller side sent (its own record of drive_command)
            sent = sorted({step_of_ns(cdr.stamp_ns(d), rate) for _, _, _, d in
                           iter_raw(out / "bag", {"/drive_command"})})
            before_cut = [k for k in sent if k <= stop["step"]]
            if before_cut and before_cut[-1] < stop["step"]:
                break
            # commands still came when the drive side stopped: its monitor stopped it before
            # the cut (late commands: right, but not the case under test). Seen once at
            # 100 Hz in a quiet fresh-clone run on a slow host (11 of 20 late at step 125)
        assert stop["at_rest_step"] is not None, stop  # at rest, then holding
        assert stop["peak_torque_nm"] <= LIMITS[0]  # (the auxiliary drives clip at theirs)
        assert stop["drift_m"] <= 1e-4, stop  # the hold: no drift
        # within its watchdog and deadline window of the last command it had: the link's last
        p = P.load_file(PAPER)
        budget = (p.supervisor.watchdog_s + p.supervisor.deadline_window_s) * rate + 10
        # commands had stopped coming (the cut), and the stop came within that budget
        assert 0 < stop["step"] - before_cut[-1] <= budget, (stop, before_cut[-5:])
        # the controller side's bag holds every message its recorder received
        closed = [line for line in logs["recorder"].splitlines() if "bag closed" in line]
        assert closed, logs["recorder"][-2000:]
        received = int(closed[-1].split("bag closed: ")[1].split(" ")[0])
        meta = (out / "bag" / "metadata.yaml").read_text()
        import yaml
        assert yaml.safe_load(meta)["rosbag2_bagfile_information"]["message_count"] == received
        figures["link cut for good" if cut_s is None else "link cut 200 ms"] = {
            "latency_ms": stats["latency_ms"], "late": stats["late_fraction"],
            "stop_after_last_command_steps": stop["step"] - before_cut[-1],
            "stop_time_s": stop["time_s"], "stop_distance_m": stop["distance_m"],
            "peak_torque_nm": stop["peak_torque_nm"]}
    print(json.dumps({"two hosts, realtime": figures}))
