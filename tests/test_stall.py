"""A loop node that stalls for longer than MAX_AHEAD_STEPS (a second at 1 kHz) must take the
present when it wakes, in realtime; in lockstep a stamp that far ahead is still rejected.
The controller is built in this process and fed messages directly (no spinning, no peers)."""

import os
import time

import pytest
import rclpy

from pmech_ros.core import trajectory as traj
from pmech_ros.core.scalar import Model
from pmech_ros.interfaces.layouts import JointStates, ReferenceSample, decode_joint_state
from pmech_ros.nodes.common import MAX_AHEAD_STEPS
from tests.conftest import PAPER
from tests.rosutil import new_domain


@pytest.fixture(params=["realtime", "lockstep"])
def controller(request):
    from pmech_ros.nodes.controller_node import ControllerNode
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain())
    node = ControllerNode(context=context, use_global_arguments=False, cli_args=[
        "--ros-args", "--params-file", str(PAPER), "-p",
        f"simulation.timing:={request.param}"])
    yield request.param, node
    node.destroy_node()
    rclpy.shutdown(context=context)


def feed(node, k):
    """Step k's reference and a joint state on it (as if tracking exactly)."""
    model = Model(node.params)
    law = traj.from_params(node.params)
    r = traj.reference(model, law, k * node.dt)
    rate = node.rate_hz
    node.on_reference(decode_joint_state(ReferenceSample(k, r).encode(rate)))
    node.on_state(decode_joint_state(JointStates(k, r.q, r.q_dot, r.phi, r.phi_dot).encode(rate)))


def test_a_stalled_controller_takes_the_present_in_realtime_only(controller):
    timing, node = controller
    for k in range(3):
        feed(node, k)
    assert node.last_k == 2 and not node.rejected
    node.last_step_wall = time.monotonic() - 3.0  # as if it had been stalled for 3 s
    jump = 2 + MAX_AHEAD_STEPS + 1500
    feed(node, jump)
    if timing == "realtime":
        assert node.last_k == jump and not node.rejected  # 3000 steps of wall time passed
        feed(node, jump + 1)
        assert node.last_k == jump + 1
    else:
        assert node.last_k == 2  # lockstep: nobody moves while a node stalls, so it is bogus
        assert node.rejected.get("joint_states", 0) >= 1


def test_a_lost_trajectory_brakes_from_the_last_reference_and_reanchors_where_it_is():
    """The controlled stop in the controller, fed directly: when the reference goes stale it
    brakes from the last reference's position and velocity; a measurement far from that path
    (the mechanism coasted while the drives were torque-free) starts the stop again from
    where the mechanism is, instead of pulling it back."""
    from pmech_ros.nodes.controller_node import REANCHOR_M, ControllerNode
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=new_domain())
    node = ControllerNode(context=context, use_global_arguments=False, cli_args=[
        "--ros-args", "--params-file", str(PAPER), "-p", "simulation.timing:=realtime"])
    try:
        model = Model(node.params)
        sent = []
        node.pub.publish = sent.append  # the requests, as bytes
        for k in range(10):
            feed(node, k)
        last = traj.reference(model, traj.from_params(node.params), 9 * node.dt)
        node.last_ref_wall = time.monotonic() - 1.0  # the trajectory node has gone quiet

        def state(k, x, v):
            m = model.maps(*x, *v)
            return decode_joint_state(JointStates(k, (m.q1, m.q2), (m.qd1, m.qd2),
                                                  (m.phi1, m.phi2), (m.pd1, m.pd2)
                                                  ).encode(node.rate_hz))
        node.on_state(state(10, last.x, last.x_dot))
        assert node.holding is not None and node.path_stop is not None
        law = node.path_stop.law
        assert (law.t0, law.x0, law.v0) == (last.t, last.x, last.x_dot)
        assert node.last_k == 10 and len(sent) == 11
        # 10 mm off the stop's path: re-anchored there, at rest-bound from its own velocity
        off = (last.x[0] + 2 * REANCHOR_M, last.x[1])
        node.on_state(state(11, off, (0.01, 0.0)))
        assert node.path_stop.law.t0 == 11 * node.dt
        assert node.path_stop.law.x0 == pytest.approx(off, abs=1e-9)
        assert node.path_stop.law.v0 == pytest.approx((0.01, 0.0), abs=1e-9)
        # on the new path: kept
        brake = node.path_stop.law
        x12 = brake.sample1(12 * node.dt)[0]
        node.on_state(state(12, x12, brake.sample1(12 * node.dt)[1]))
        assert node.path_stop.law is brake and node.last_k == 12 and len(sent) == 13
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


STALLING_NODE = """
import time, rclpy
from pmech_ros.nodes.common import spin
rclpy.init()
node = rclpy.create_node("pmech_stalling")
calls = []
def tick():
    calls.append(1)
    if len(calls) == 20:
        time.sleep(0.35)  # the executor stuck: the dump must name this line's function
node.create_timer(0.01, tick)
spin([node], done=lambda: len(calls) > 40)
print("spun", len(calls), flush=True)
"""


@pytest.mark.parametrize("wanted", [True, False])
def test_a_stalled_executor_dumps_every_threads_stack_when_asked(wanted):
    """PMECH_DUMP_STALL=1 (rt/stall_dump.py): a process whose executor stops for longer than
    STALL_S gets its threads' stacks in its log once, naming where it is stuck; without the
    variable, nothing."""
    import subprocess
    import sys

    from tests.rosutil import ros_env
    env = ros_env(new_domain())
    env.pop("PMECH_DUMP_STALL", None)
    if wanted:
        env["PMECH_DUMP_STALL"] = "1"
    out = subprocess.run([sys.executable, "-c", STALLING_NODE], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and "spun" in out.stdout, out.stderr
    if wanted:
        assert "most recent call first" in out.stderr and 'in tick' in out.stderr, out.stderr
        assert out.stderr.count("most recent call first") == 1  # once per stall
    else:
        assert "most recent call first" not in out.stderr, out.stderr
