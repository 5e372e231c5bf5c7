"""The cell's lifecycle manager: drives the managed nodes (supervisor, plant) through
configure and activate at start, and the controlled stop at the end (deactivate), by their
standard ``~/change_state`` services, as nav2's lifecycle_manager or `ros2 lifecycle set` do.

`pmech run` uses it in its own process; any other manager works as well (the nodes are plain
rclpy lifecycle nodes).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Int64
from std_srvs.srv import Trigger

from ..core.stop import REST_RATE
from ..core.supervisor import FAULT, HOLD
from ..interfaces.contract import MANAGED_NODES
from ..core.cell import StopRecord
from ..interfaces.layouts import (BadMessage, JointStates, StopReport, SupervisorState,
                                  decode_joint_state)
from ..rt.env import localhost_here
from .qos import JOB_QOS, LOOP_SUB_QOS, VIEW_QOS

MANAGED = MANAGED_NODES  # activation order: the supervisor arms first


# the primary state each transition ends in (lifecycle_msgs labels)
GOALS = {Transition.TRANSITION_CONFIGURE: "inactive", Transition.TRANSITION_ACTIVATE: "active",
         Transition.TRANSITION_DEACTIVATE: "inactive", Transition.TRANSITION_CLEANUP:
         "unconfigured"}


class LifecycleError(RuntimeError):
    """A transition that did not happen (the message names the node and the transition)."""


class Manager:
    def __init__(self, namespace: str = "", rate_hz: float = 1000.0,
                 names: Sequence[str] = MANAGED, domain_id: int | None = None):
        localhost_here()
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.node = rclpy.create_node("pmech_lifecycle_manager", namespace=ns,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.names = tuple(names)
        self.rate_hz = rate_hz
        self.change = {n: self.node.create_client(ChangeState, f"{n}/change_state")
                       for n in self.names}
        self.get = {n: self.node.create_client(GetState, f"{n}/get_state") for n in self.names}
        self.authority: str | None = None
        self.rates: tuple[float, ...] | None = None  # the joints' last rates (path_stop)
        # supervisor/state comes every step: taken only for a controlled stop (a manager that
        # spins meanwhile, as a drive driver's cell's does, would take 1000 a second)
        self.state_sub: Any = None
        # a drive driver's cell ends when the record has the job's last step (the driver
        # goes on: it is not the cell's to end)
        self.recorder_ready = False
        self.progress = -1
        self.progress_at = time.monotonic()  # when progress last moved
        self.node.create_subscription(Bool, "recorder/ready", self._on_ready, JOB_QOS)
        # the cell's typed stop reports (core/cell.py): a launcher whose peer died waits
        # for the stop it caused to reach rest
        self.stops: list[tuple[float, StopRecord]] = []  # (arrival, monotonic s; record)
        self.node.create_subscription(DiagnosticArray, "stops", self._on_stop, JOB_QOS,
                                      raw=True)
        self.node.create_subscription(Int64, "recorder/progress", self._on_progress, VIEW_QOS)

    def _on_ready(self, msg: Bool) -> None:
        self.recorder_ready = self.recorder_ready or bool(msg.data)

    def _on_stop(self, data: bytes) -> None:
        try:
            self.stops.append((time.monotonic(), StopReport.decode(data, self.rate_hz).record))
        except BadMessage:
            pass  # the stop's node logs it; a manager only watches

    def at_rest_since(self, since: float) -> StopRecord | None:
        """A stop that carried the mechanism and reported it at rest after ``since``."""
        return next((r for t, r in self.stops if t >= since and r.carried and r.at_rest),
                    None)

    def _on_progress(self, msg: Int64) -> None:
        if int(msg.data) > self.progress:
            self.progress = int(msg.data)
            self.progress_at = time.monotonic()

    def progress_stood_s(self) -> float:
        """How long the record's progress has not moved (since the manager began to watch
        it, before its first step)."""
        return time.monotonic() - self.progress_at

    def _on_state(self, data: bytes) -> None:
        try:
            self.authority = SupervisorState.decode(data, self.rate_hz).authority
        except BadMessage:
            pass  # the supervisor's own diagnostics count it; a manager only watches

    def _call(self, client: Any, request: Any, timeout: float) -> Any:
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def wait_for(self, timeout: float, alive: Callable[[], bool] = lambda: True) -> None:
        """Until every managed node offers its services, both (the nodes start in ~0.4 s
        each; a request to a service not yet matched is lost)."""
        end = time.monotonic() + timeout
        for n in self.names:
            while not (self.change[n].service_is_ready() and self.get[n].service_is_ready()):
                if not alive():
                    raise LifecycleError(f"{n}: a process of the cell died during start-up")
                if time.monotonic() > end:
                    raise LifecycleError(f"{n}: no lifecycle service within {timeout:g} s")
                self.executor.spin_once(timeout_sec=0.05)

    def transition(self, name: str, transition_id: int, label: str, timeout: float = 10.0
                   ) -> None:
        """Ask for a transition and wait for its answer. A service's answer can be lost while
        the server has not yet matched this client's response reader (a DDS service race;
        beside a CPU hog a deactivate went unanswered for 10 s), so an unanswered request is
        checked against the node's state (the goal reached: done) and sent again."""
        goal = GOALS[transition_id]
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            response = self._call(self.change[name], ChangeState.Request(
                transition=Transition(id=transition_id)), min(2.0, max(left, 0.1)))
            if response is not None:
                if response.success or self.state(name, 2.0) == goal:
                    return
                raise LifecycleError(f"{name}: '{label}' refused (see its log)")
            if self.state(name, 2.0) == goal:
                return  # it happened; only the answer was lost
            if time.monotonic() > end:
                raise LifecycleError(f"{name}: no answer to '{label}' within {timeout:g} s")

    def state(self, name: str, timeout: float = 5.0) -> str:
        """The node's lifecycle state; "unknown" if it has not answered within ``timeout``.
        An unanswered request is sent again each second: its answer can be lost as a
        transition's can (a suite beside a CPU hog once read "unknown" right after
        start-up), and asking is harmless."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            response = self._call(self.get[name], GetState.Request(), min(1.0, max(left, 0.1)))
            if response is not None:
                return str(response.current_state.label)
            if time.monotonic() >= end:
                return "unknown"

    def bring_up(self, timeout: float = 30.0, alive: Callable[[], bool] = lambda: True,
                 before_activate: Callable[[], None] = lambda: None) -> None:
        """configure every managed node, then (after ``before_activate``) activate them in
        order (supervisor first)."""
        self.wait_for(timeout, alive)
        for n in self.names:
            self.transition(n, Transition.TRANSITION_CONFIGURE, "configure")
        before_activate()
        for n in self.names:
            self.transition(n, Transition.TRANSITION_ACTIVATE, "activate")

    def bring_up_with_driver(self, driver: str, subscribers: int, timeout: float = 30.0,
                             alive: Callable[[], bool] = lambda: True) -> None:
        """A drive driver in place of the plant: found by its lifecycle services and
        configured; then the cell's nodes (the supervisor's activation waits until the loop
        has matched the driver's joint_states); then the driver activated once the recorder
        is ready and ``subscribers`` nodes listen to ``joint_states``: its step 0 is the
        job's."""
        self.bring_up(timeout, alive, lambda: self.prepare_driver(driver, timeout, alive))
        self.start_driver(driver, subscribers, timeout, alive)

    def prepare_driver(self, driver: str, timeout: float, alive: Callable[[], bool]) -> None:
        """Find the driver, bring it to inactive with no run begun (step 0 comes next)."""
        change = self.node.create_client(ChangeState, f"{driver}/change_state")
        self.change[driver] = change
        self.get[driver] = self.node.create_client(GetState, f"{driver}/get_state")
        end = time.monotonic() + timeout
        while not change.service_is_ready():
            if not alive():
                raise LifecycleError("a process of the cell died while waiting for the driver")
            if time.monotonic() > end:
                raise LifecycleError(
                    f"no drive driver '{driver}' within {timeout:g} s (no {driver}/change_state "
                    "service): start it first, unconfigured (e.g. `drive_driver --ros-args "
                    "--params-file CONFIG -p autostart:=false`), or name yours with --driver-node")
            self.executor.spin_once(timeout_sec=0.05)
        state = self.state(driver)
        if state == "active":
            raise LifecycleError(
                f"{driver} is active already: a driver's steps count from its activation, so "
                f"the cell must activate it (`ros2 lifecycle set {driver} deactivate`, then "
                "`cleanup`; or start it with -p autostart:=false)")
        if state == "inactive":  # configured (maybe after a run): start over at step 0
            self.transition(driver, Transition.TRANSITION_CLEANUP, "cleanup")
        self.transition(driver, Transition.TRANSITION_CONFIGURE, "configure")

    def start_driver(self, driver: str, subscribers: int, timeout: float,
                     alive: Callable[[], bool]) -> None:
        """Activate it once the cell listens (its step 0 is the job's)."""
        end = time.monotonic() + timeout
        topic = self.node.resolve_topic_name("joint_states")
        while not (self.recorder_ready and self.node.count_subscribers(topic) >= subscribers):
            if not alive():
                raise LifecycleError("a process of the cell died while it came up")
            if time.monotonic() > end:
                raise LifecycleError(
                    f"the cell was not ready for the driver within {timeout:g} s (recorder "
                    f"ready: {self.recorder_ready}, joint_states subscribers: "
                    f"{self.node.count_subscribers(topic)} of {subscribers})")
            self.executor.spin_once(timeout_sec=0.02)
        self.transition(driver, Transition.TRANSITION_ACTIVATE, "activate")
        self.progress_at = time.monotonic() + 1.0  # its first steps' record may take a second

    def release_driver(self, driver: str) -> str:
        """After the job and the controlled stop: the drives disabled and the driver back to
        unconfigured (silent, ready for the next job's step 0)."""
        try:
            self.transition(driver, Transition.TRANSITION_DEACTIVATE, "deactivate")
            self.transition(driver, Transition.TRANSITION_CLEANUP, "cleanup")
        except LifecycleError as e:
            return f"{driver} not released ({e})"
        return f"{driver} deactivated (drives torque-free) and cleaned up"

    def path_stop(self, timeout: float) -> str:
        """The controller brakes along the path (``controller_node/stop``) and the joints come
        to rest (every rate below REST_RATE, from ``joint_states``); what happened, in
        words ("" if the controller offers no stop: the supervisor's stop alone)."""
        client = self.node.create_client(Trigger, "controller_node/stop")
        try:
            if not client.wait_for_service(timeout_sec=0.5):
                return ""
            answer = self._call(client, Trigger.Request(), 2.0)
            if answer is None or not answer.success:
                return f"no stop along the path ({answer.message if answer else 'no answer'})"
            self.rates = None
            sub = self.node.create_subscription(JointState, "joint_states", self._on_joints,
                                                LOOP_SUB_QOS, raw=True)
            end = time.monotonic() + timeout
            try:
                while time.monotonic() < end:
                    self.executor.spin_once(timeout_sec=0.02)
                    if self.rates is not None and max(map(abs, self.rates)) < REST_RATE:
                        return f"braked along the path ({answer.message}), at rest"
            finally:
                self.node.destroy_subscription(sub)
            return f"braked along the path ({answer.message}), not at rest in {timeout:g} s"
        finally:
            self.node.destroy_client(client)

    def _on_joints(self, data: bytes) -> None:
        try:
            js = JointStates.decode(decode_joint_state(data), self.rate_hz)
        except BadMessage:
            return
        self.rates = (*js.q_dot, *js.phi_dot)

    def controlled_stop(self, timeout: float = 3.0) -> str:
        """The job's stop: the controller brakes along the path to rest (``path_stop``),
        then the supervisor is deactivated (its own stop, which holds at rest), and this
        waits until it holds. Returns what happened, in words."""
        along = self.path_stop(timeout)
        self.authority = None
        if self.state_sub is None:
            self.state_sub = self.node.create_subscription(
                DiagnosticArray, "supervisor/state", self._on_state, LOOP_SUB_QOS, raw=True)
        try:
            self.transition("supervisor_node", Transition.TRANSITION_DEACTIVATE, "deactivate",
                            timeout=5.0)
        except LifecycleError as e:
            return f"no controlled stop ({e})"
        end = time.monotonic() + timeout
        while self.authority not in (HOLD, FAULT) and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        outcome = {HOLD: "at rest, held", FAULT: "FAULT (torque-free)"}.get(
            self.authority or "", f"not at rest within {timeout:g} s")
        # category 2: the drives stay powered and hold (the plant stays active). Disabling
        # them at rest lets the last 1e-3 rad/s coast on: 0.4 mm in a second, measured here
        return f"controlled stop: {along + '; ' if along else ''}{outcome}"

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)


def main(argv: Sequence[str] | None = None) -> int:
    """``lifecycle_manager [--namespace NS] [--rate HZ]``: bring the cell's managed nodes up
    (wherever they run: a loop_container holds several), stay until SIGINT/SIGTERM, then make
    the controlled stop. What `pmech run` does in its own process, for a launch file (as
    nav2's lifecycle_manager is to its nodes)."""
    import argparse
    import signal
    import sys
    parser = argparse.ArgumentParser(prog="lifecycle_manager")
    parser.add_argument("--namespace", default="")
    parser.add_argument("--rate", type=float, default=1000.0, help="loop rate, Hz")
    parser.add_argument("--timeout", type=float, default=60.0, help="bring-up time-out, s")
    parser.add_argument("--driver", default="", help="a drive driver's node name: no plant, "
                        "bring it up after the cell (pmech run --driver topic)")
    parser.add_argument("--listeners", type=int, default=2,
                        help="with --driver: processes that subscribe to joint_states")
    args, _ = parser.parse_known_args(argv)  # launch may append --ros-args
    names = tuple(n for n in MANAGED if not (args.driver and n == "plant_node"))
    manager = Manager(args.namespace, args.rate, names)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # the controlled stop, as on Ctrl-C
    signal.signal(signal.SIGTERM, on_term)
    try:
        if args.driver:
            manager.bring_up_with_driver(args.driver, args.listeners, args.timeout)
        else:
            manager.bring_up(timeout=args.timeout)
        print(f"lifecycle_manager: {', '.join((*names, args.driver))} active",
              file=sys.stderr, flush=True)
        while True:
            manager.executor.spin_once(timeout_sec=0.2)
    except LifecycleError as e:
        print(f"lifecycle_manager: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"lifecycle_manager: {manager.controlled_stop()}", file=sys.stderr)
        if args.driver:
            print(f"lifecycle_manager: {manager.release_driver(args.driver)}", file=sys.stderr)
        return 0
    finally:
        manager.close()


if __name__ == "__main__":
    raise SystemExit(main())
