"""`pmech bench kill`: peer death, repeated. A realtime cell; one node
SIGKILLed (by PID) at a random time; judged from its bag, in plant time, against the stop
policy (core/cell.py): whichever peer died, the mechanism comes to rest by the stop the policy
names for it (the controller's path stop for a lost trajectory, the supervisor's joint brake
for a lost controller, the drives' own for a lost supervisor):

- at rest within 0.4 s of the kill (``BOUND_S``), the typed stop record saying so and the
  joint rates of the record's states agreeing (every one below ``stop.REST_RATE`` from then on);
- no energy put in once the stop began (a joint brake): the positive work of the applied
  torques on their joints at most 1 % of what was taken out;
- drift after rest at most 0.1 mm (the output point from the encoders);
- no applied torque above a drive's limit; the bag complete (the plant's joint state of every
  step, before and after the kill, to the end of the hold).

The loss-of-control monitors are off (as in the fault tests): a 5-process realtime cell on
2 cores misses deadlines, and what is judged here is the kill, not the load.
"""

from __future__ import annotations

import json
import math
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..rt.env import ros_env

KILL_LATEST_S = 2.5  # plant time 1.3-3.5 s: the type-II crossing at 2.37 s falls in it
DRIFT_M = 1e-4
BOUND_S = 0.4  # at rest within this of the kill (the stop policy's bound, core/cell.py)


def _wait(cond: Any, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


NODES = ("trajectory_node", "controller_node", "supervisor_node", "plant_node")


def run_and_kill(node: str, delay_s: float, env: dict[str, str], out: Path) -> float:
    """The cell as five processes (each node its own, as ``ros2 run`` starts them, so the
    others run on after the kill), realtime at 1 kHz; ``node`` SIGKILLed ``delay_s`` after
    the plant's first progress report (at 1 s), the rest ended by SIGINT 2 s later (the recorder
    last, so the bag is closed). The kill's wall time (ns)."""
    out.mkdir(parents=True)
    common = ["--ros-args", "--params-file", "config/paper.yaml", "-p",
              "simulation.timing:=realtime", "-p", "simulation.duration_s:=10.0",
              "-p", "supervisor.following_error_m:=10.0", "-p",
              "supervisor.max_late_fraction:=1.0"]
    logs = {}
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(name: str, *extra: str) -> None:
        logs[name] = open(out / f"{name}.log", "wb")
        procs[name] = subprocess.Popen([sys.executable, "-m", f"pmech_ros.nodes.{name}",
                                        *common, *extra], env=env, stdout=logs[name],
                                       stderr=subprocess.STDOUT)
    try:
        start("recorder_node", "-p", f"output:={out / 'bag'}")
        for name in NODES:
            start(name, *(["-p", "start_subscribers:=3"] if name == "plant_node" else []))
        plant_log = out / "plant_node.log"
        if not _wait(lambda: "progress " in plant_log.read_text(errors="replace"), 60):
            raise RuntimeError(f"the cell did not start ({plant_log})")
        time.sleep(delay_s)
        killed = time.time_ns()
        procs[node].send_signal(signal.SIGKILL)  # by PID: a process this benchmark started
        procs[node].wait(10)
        time.sleep(2.0)  # the drives' response and the stop, then some holding
        return float(killed)
    finally:
        for name in [*NODES, "recorder_node"]:  # the recorder last: it closes the bag
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)
        for f in logs.values():
            f.close()


def judge(bag: Path, node: str, killed_ns: float, params: Any) -> dict[str, Any]:
    """The kill's verdict from the bag (see the module docstring)."""
    from ..bag.reader import iter_raw, stops_from_bag
    from ..core.control import measured_from_joints
    from ..core.scalar import Model
    from ..core.stop import REST_RATE
    from ..interfaces.layouts import JointStates, decode_joint_state
    rate = float(params.simulation.rate_hz)
    states: dict[int, Any] = {}
    logged: dict[int, int] = {}
    for _, _, t, data in iter_raw(bag, {"/joint_states"}):
        js = JointStates.decode(decode_joint_state(data), rate)
        states.setdefault(js.k, js)
        logged.setdefault(js.k, t)
    steps = sorted(states)
    after = [k for k in steps if logged[k] >= killed_ns]
    if not after:
        return {"ok": False, "why": "the plant stopped before the kill"}
    k_kill = after[0]
    limit, aux_limit = (float(params.supervisor.torque_limit_nm),
                        float(params.supervisor.aux_torque_limit_nm))
    peak = max(max(abs(v) for v in states[k].effort_main) for k in steps)
    peak_aux = max(max(abs(v) for v in states[k].effort_aux) for k in steps)
    within = peak <= limit + 1e-9 and peak_aux <= aux_limit + 1e-9
    gap_js = [k for k in range(steps[0], steps[-1] + 1) if k not in states]
    complete = not gap_js and steps[0] == 0
    out: dict[str, Any] = {"kill_step": k_kill, "peak_nm": peak, "peak_aux_nm": peak_aux,
                           "within_limits": within, "bag_complete": complete,
                           "missing_states": len(gap_js)}
    # the stop the kill caused: the first that carried the mechanism, decided after it
    stops = [r for r in stops_from_bag(bag, rate) if r.carried
             and (r.decided_step if r.decided_step is not None else r.step) >= k_kill - 5]
    if not stops:
        return {**out, "ok": False, "why": "no stop was reported after the kill"}
    stop = stops[0]
    out.update({"by": stop.node, "cause": stop.cause, "stop": stop.stop})

    def rates(k: int) -> float:
        js = states[k]
        return max(map(abs, (*js.q_dot, *js.phi_dot)))
    # at rest by the joint states themselves: every rate below REST_RATE from then on
    moving = [k for k in steps if k >= k_kill and rates(k) >= REST_RATE]
    k_rest = (moving[-1] + 1) if moving else k_kill
    rest_s = (k_rest - k_kill) / rate
    out.update({"rest_s": rest_s, "record_at_rest": stop.at_rest})
    # energy: the effort of state k + 1 was applied during step k (msg_docs/)
    work = [float(np.dot((*states[k + 1].effort_main, *states[k + 1].effort_aux),
                         np.subtract((*states[k + 1].q, *states[k + 1].phi),
                                     (*states[k].q, *states[k].phi))))
            for k in range(stop.step, k_rest) if k in states and k + 1 in states]
    taken = -sum(w for w in work if w < 0)
    added = sum(w for w in work if w > 0)
    out["energy_added_share"] = added / taken if taken > 0 else 0.0
    model, prev = Model(params), (0.0, 0.01)
    points = []
    for k in steps:
        js = states[k]
        m = measured_from_joints(model, k / rate, js.q, js.q_dot, js.phi, js.phi_dot, prev)
        prev = m.x
        if k >= k_rest:
            points.append(m.x)
    drift = (float(np.max(np.linalg.norm(np.subtract(points, points[0]), axis=1)))
             if len(points) > 1 else math.inf)
    out["drift_m"] = drift
    safe = (rest_s <= BOUND_S and stop.at_rest and drift <= DRIFT_M
            and (stop.stop != "joint brake" or out["energy_added_share"] <= 0.01)
            and k_rest < steps[-1])
    out["safe"] = bool(safe)
    out["ok"] = bool(safe and within and complete)
    return out


def bench_kill(runs: int = 20, seed: int = 1) -> list[str]:
    from ..core import params as P
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "93")
    params = P.load_file("config/paper.yaml")
    rng = random.Random(seed)
    lines = ["## peer death: SIGKILL at a random time, judged in plant time from the bag",
             "", f"{runs} runs per node; five processes (each node its own), realtime 1 kHz; "
             f"kill 0.3-{KILL_LATEST_S:g} s after the plant's first progress report; monitors "
             "off (module docstring)", "",
             "| killed | ok | stopped by | at rest (s after the kill: median / max) | bound | "
             "energy put in (worst share) | drift after rest (worst) | peak N m | bag complete |",
             "|---|---|---|---|---|---|---|---|---|"]
    for node in NODES[:3]:
        verdicts = []
        for _ in range(runs):
            with tempfile.TemporaryDirectory() as d:
                out = Path(d) / "run"
                killed = run_and_kill(node, rng.uniform(0.3, KILL_LATEST_S), env, out)
                v = judge(out / "bag", node, killed, params)
            verdicts.append(v)
            print(f"bench kill: {node}: {json.dumps(v)}", file=sys.stderr, flush=True)
        rest = [v["rest_s"] for v in verdicts if "rest_s" in v] or [math.nan]
        drift = [v["drift_m"] for v in verdicts if "drift_m" in v] or [math.nan]
        by = sorted({f"{v['by']} ({v['cause']})" for v in verdicts if "by" in v})
        lines.append(
            f"| {node} | {sum(v['ok'] for v in verdicts)}/{runs} | {', '.join(by) or '-'} | "
            f"{float(np.median(rest)):.3f} / {max(rest):.3f} | {BOUND_S:g} s | "
            f"{max(v.get('energy_added_share', 0.0) for v in verdicts):.2%} | "
            f"{max(drift) * 1e6:.1f} µm | "
            f"{max(v.get('peak_nm', 0.0) for v in verdicts):.1f} | "
            f"{sum(bool(v.get('bag_complete')) for v in verdicts)}/{runs} |")
    return lines
