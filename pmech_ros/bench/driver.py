"""`pmech bench driver`: the cell against a drive driver in its own process: the
template driver (drivers/driver_node.py, a Python node that answers in ~0.1 ms) and
`pmech run --driver topic`, N runs each way, against the floor of the same two processes
with nothing to compute (a trivial answerer that sends zero torque for each state) measured
in the same run. The driver measures the round trip (state out to its command in)."""

from __future__ import annotations

import json
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from lifecycle_msgs.msg import Transition

from ..drivers.driver_node import NAME
from ..rt.affinity import allowed, cpu_list, placement
from ..rt.env import ros_env
from ..rt.fifo_guard import fifo_allowed
from ..rt.proc import steal_s
from .cell import _spread, run_cell

CONFIG = "config/paper.yaml"


def start_driver(env: dict[str, str], stats: Path, fifo: int, *extra: str
                 ) -> subprocess.Popen[bytes]:
    """The template driver, unconfigured (a manager brings it up), on SCHED_FIFO ``fifo`` if
    not 0; its log beside ``stats`` (driver.log)."""
    with open(stats.with_suffix(".log"), "wb") as log:  # (the child has its own copy)
        return subprocess.Popen([sys.executable, "-m", "pmech_ros.drivers.driver_node",
                                 "--ros-args", "--params-file", CONFIG, "-p",
                                 "simulation.timing:=realtime", "-p", f"stats_file:={stats}",
                                 "-p", "autostart:=false",
                                 *(["-p", f"realtime_priority:={fifo}"] if fifo else []),
                                 *extra], env=env, stdout=log, stderr=subprocess.STDOUT)


def end(proc: subprocess.Popen[bytes]) -> None:
    """By PID: SIGINT (the driver writes its statistics), SIGKILL if it hangs."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def one_run(env: dict[str, str], fifo: int, duration: float, cpus: str = "auto",
            keep: Path | None = None) -> dict[str, Any]:
    """The template driver (unconfigured) and the external cell (``--loop-cpus cpus``); the
    summary with the driver's statistics in it. Where the loop is pinned, the driver runs on
    the other CPUs (its ``cpu_affinity``), as docs/drivers.md places it: left free, it may
    land on the loop's CPU, where two FIFO processes take turns (p99 1.8-2.9 ms, and
    deadline stops). A run that does not end ok is kept in ``keep`` with the driver's log
    and statistics."""
    where = placement(cpus, by_default=fifo > 0)
    with tempfile.TemporaryDirectory() as d:
        stats = Path(d) / "driver.json"
        driver = start_driver(env, stats, fifo,
                              *(["-p", f"cpu_affinity:={cpu_list(where.rest)}"] if where
                                else []))
        try:
            time.sleep(0.5)
            steal = steal_s()
            summary = run_cell(env, "--mode", "realtime", "--driver", "topic",
                               "--duration", str(duration), "--loop-cpus", cpus,
                               *(["--realtime-priority", str(fifo)] if fifo else []),
                               failed_ok=True, keep=keep)
            summary["steal_ms"] = (steal_s() - steal) * 1e3
        finally:
            end(driver)
        summary["driver_stats"] = json.loads(stats.read_text())
        if "kept" in summary:
            for f in (stats, stats.with_suffix(".log")):
                shutil.copy(f, Path(summary["kept"]) / f.name)
        return summary


def floor_run(env: dict[str, str], duration: float, fifo: int = 0) -> dict[str, Any]:
    """The template driver against a trivial answerer (two processes, nothing computed; both
    on SCHED_FIFO ``fifo`` if not 0, as a FIFO way's cell and driver are), brought up and
    down as the cell's manager does (nodes/manager.py), once the answerer has matched the
    driver both ways: the floor's step 0 has its answer, as the cell's has (started on its
    own, the driver's first 10-40 steps went unanswered while the answerer matched it)."""
    from ..nodes.manager import Manager
    with tempfile.TemporaryDirectory() as d:
        stats = Path(d) / "driver.json"
        driver = start_driver(env, stats, fifo, "-p", "simulation.start_at_rest:=true")
        echo = subprocess.Popen([sys.executable, "-m", "pmech_ros.bench.driver", "answer",
                                 str(duration + 60.0), str(fifo)], env=env,
                                stdout=subprocess.PIPE)
        manager = Manager(names=(), domain_id=int(env["ROS_DOMAIN_ID"]))
        try:
            assert echo.stdout is not None
            if not select.select([echo.stdout], [], [], 60.0)[0] or \
                    echo.stdout.readline().strip() != b"matched":
                raise RuntimeError("bench driver: the floor's answerer matched no driver")
            manager.prepare_driver(NAME, 30.0, lambda: driver.poll() is None)
            manager.transition(NAME, Transition.TRANSITION_ACTIVATE, "activate")
            time.sleep(duration)
            manager.release_driver(NAME)  # answered to the end, as the cell's is
        finally:
            manager.close()
            end(echo)
            end(driver)
        return dict(json.loads(stats.read_text()))


def answer(seconds: float, fifo: int = 0) -> None:
    """The trivial answerer: zero torque for each joint state, at once (raw CDR, EventsExecutor,
    as the cell's nodes; every thread on SCHED_FIFO ``fifo`` if not 0, as the cell's loop);
    says ``matched`` on stdout once it has matched a driver both ways, and ends after
    ``seconds`` or on SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    from ..interfaces import cdr
    from ..interfaces.layouts import DriveCommand
    from ..interfaces.stamps import step_of_ns
    from ..nodes.common import make_executor, raise_priority
    from ..nodes.qos import LOOP_QOS, LOOP_SUB_QOS_NEWEST
    rclpy.init()
    node = rclpy.create_node("pmech_answerer")
    pub = node.create_publisher(JointState, "drive_command", LOOP_QOS)

    def on_state(data: bytes) -> None:
        stamp = cdr.stamp_ns(data)
        if stamp is not None:
            k = step_of_ns(stamp, 1000.0)
            pub.publish(DriveCommand(k, (0.0, 0.0), (0.0, 0.0)).encode(1000.0))
    sub = node.create_subscription(JointState, "joint_states", on_state, LOOP_SUB_QOS_NEWEST,
                                   raw=True)
    executor = make_executor()
    executor.add_node(node)
    if fifo:
        why = raise_priority(fifo)
        if why:
            print(f"answerer: SCHED_FIFO {fifo} not applied: {why}", file=sys.stderr)
    end_at = time.monotonic() + seconds
    matched = False
    try:
        while time.monotonic() < end_at and rclpy.ok():
            executor.spin_once(timeout_sec=0.02)
            # matched, not only seen in the graph (a run whose answerer had only seen the
            # driver's publisher lost its first 52 steps)
            if not matched and pub.get_subscription_count() and sub.get_publisher_count():
                matched = True
                print("matched", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # SIGINT: rclpy's handler has shut the context down already
    finally:
        executor.shutdown()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def bench_driver(runs: int = 10, duration: float = 3.0) -> list[str]:
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "93")
    lock = run_cell(env, "--duration", str(duration))
    lock_err, lock_hand = lock["max_tracking_error_m"], len(lock["handovers"])
    # the loop pinned to a CPU of its own (rt/affinity.py; the default with FIFO) or not
    last = str(max(allowed(), default=0))
    ways = [("normal scheduling", 0, "auto"), ("normal scheduling, pinned", 0, last)]
    if fifo_allowed():
        ways += [("SCHED_FIFO 50 (cell and driver), unpinned", 50, "none"),
                 ("SCHED_FIFO 50 (cell and driver), pinned", 50, "auto")]
    got: dict[str, list[dict[str, Any]]] = {w: [] for w, _, _ in ways}
    # the floor as each way's scheduling has it (a floor at normal scheduling misses a few
    # steps in a thousand, one on FIFO about none: it is no floor for the FIFO ways)
    floor_ways = {0: "floor: template driver + trivial answerer, normal scheduling"}
    if fifo_allowed():
        floor_ways[50] = "floor: template driver + trivial answerer, SCHED_FIFO 50"
    floors: dict[str, list[dict[str, Any]]] = {w: [] for w in floor_ways.values()}
    kept = Path(tempfile.mkdtemp(prefix="pmech_bench_driver_"))  # the runs not ok
    for i in range(runs):  # interleaved: a drift of the machine touches every way alike
        for j, (way, fifo, cpus) in enumerate(ways):
            got[way].append(one_run(env, fifo, duration, cpus, kept / f"run{i}_way{j}"))
        for fifo, way in floor_ways.items():
            floors[way].append(floor_run(env, duration, fifo))
    if not any(kept.iterdir()):
        kept.rmdir()  # every run ended ok: nothing to keep
    lines = [f"## drive driver: the cell against the template driver in its own process, "
             f"realtime 1 kHz, {duration:g} s runs, {runs} of each, interleaved",
             f"- lockstep (composed, plant_node) reference: max tracking error "
             f"{lock_err * 1e6:.2f} um, {lock_hand} handovers",
             "- round trip = the driver's: its state out to that step's command in",
             "- pinned: the loop's process on the last CPU, the recorder, the launcher and "
             "the driver on the others (`--loop-cpus`, by default only with FIFO; the "
             "driver's `cpu_affinity`)",
             "- missed in a row: the longest run of steps without a command (the driver's "
             "`missed_runs`); tracking: of the runs that ended ok (a stopped run's error is "
             "the stop's, off the path)",
             "- driver skipped: periods its own timer came too late for (no state sent; the "
             "cell's effort echo counts each as a step without its command)", "",
             "| way | round trip p99 ms, median (min-max) | p50 ms | late, median (min-max) | "
             "missed, median (max) | missed in a row, max | driver skipped, median (max) | "
             "tracking um, median (min-max) | lockstep's handovers | result ok | "
             "hypervisor steal ms, median (max) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    reasons: list[str] = []  # the runs that did not end ok, and why (a median hides them)
    for way, results in [*got.items(), *((w, []) for w in floors)]:
        stats = [r["driver_stats"] for r in results] if results else floors[way]
        missed = [s["missed_fraction"] for s in stats]
        skipped = [s["skipped_fraction"] for s in stats]
        row = (f"| {way} | {_spread([s['latency_ms']['p99'] for s in stats])} | "
               f"{_spread([s['latency_ms']['p50'] for s in stats])} | "
               f"{_spread([s['late_fraction'] for s in stats], digits=3)} | "
               f"{_spread(missed, digits=3).split(' (')[0]} ({max(missed):.3f}) | "
               f"{max((b - a + 1 for s in stats for a, b in s['missed_runs']), default=0)} | "
               f"{_spread(skipped, digits=3).split(' (')[0]} ({max(skipped):.3f}) |")
        if results:
            err = [r["max_tracking_error_m"] for r in results if r["result"] == "ok"]
            hand = sum(len(r["handovers"]) == lock_hand for r in results)
            ok = sum(r["result"] == "ok" for r in results)
            steal = [r["steal_ms"] for r in results]
            tracking = _spread(err, scale=1e6) if err else "- (no run ended ok)"
            row += (f" {tracking} | {hand}/{len(results)} | {ok}/{len(results)} |"
                    f" {_spread(steal, digits=0).split(' (')[0]} ({max(steal):.0f}) |")
            reasons += [f"- {way}: {r['result']} (hypervisor steal {r['steal_ms']:.0f} ms "
                        f"in the run; kept in {r.get('kept', '-')})"
                        for r in results if r["result"] != "ok"]
        else:
            row += " - | - | - | - |"
        lines.append(row)
    if reasons:
        lines += ["", "Runs that did not end ok:", *reasons]
    lines += ["", "Target: p99 <= 1 ms, nothing missed, tracking within 2x "
              "lockstep; a driver or link too slow is stopped by the deadline monitor (tests)."]
    return lines


if __name__ == "__main__":
    if sys.argv[1:2] == ["answer"]:
        answer(float(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 0)
