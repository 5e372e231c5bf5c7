"""job_queue: the cell's job queue on ROS (``pmech job --serve``; console script
``job_queue_node``, cli/job.py). The queue's logic is core/job_queue.py.

- ``job_queue/submit`` (std_msgs/String): the path of a G-code or DXF file the server can
  read. It is planned at once: a job that cannot run (unreadable, a line refused, a point out
  of reach) fails at once with the reason and never reaches the cell.
- ``job_queue/status`` (diagnostic_msgs/DiagnosticStatus, reliable, transient local, keep
  last 5): on every change and twice a second while a job runs: ``values`` id, file, state
  (queued, running, done, failed, canceled), progress 0..1, result, out, steps, waiting, and
  when done the job's contour error, cycle time and laser figures. Level OK, WARN (canceled)
  or ERROR (failed).
- ``job_queue/cancel`` (std_srvs/Trigger): the running job stops under control (the cell's
  interrupt: the supervisor's controlled stop, beam off, then the cell ends; its bag so far
  is kept). ``job_queue/clear`` (std_srvs/Trigger): the waiting jobs are canceled.

One job at a time, each as ``pmech job FILE --cell`` in its own folder ``OUT/NNN_name`` (its
bag, summary.json and job.csv: a record per part). The cell is brought up for each job and
taken down after it (2-3 s between jobs), so a job never starts from a cell left in a state
by the one before.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..core import job as J
from ..core import simulation as sim
from ..core.job_queue import CANCELED, FAILED, Entry, JobQueue
from ..core.params import Params, override
from ..rt.env import localhost_here
from ..rt.proc import progress_of
from .qos import JOB_QOS

NODE_NAME = "job_queue"
FIGURES = ("contour_error_max_m", "contour_error_rms_m", "cycle_time_s", "programmed_time_s",
           "energy_per_length_spread", "laser_on_fraction", "max_tracking_error_m")
LEVELS = {CANCELED: DiagnosticStatus.WARN, FAILED: DiagnosticStatus.ERROR}


def progress_in(logs: Path) -> int:
    """The plant's last logged step (``progress k/n``) in a cell's logs (0: none yet)."""
    return max((progress_of(f) for f in logs.glob("*.log")), default=0)


class JobQueueNode(Node):
    def __init__(self, params: Params, child_args: list[str], out: Path, context: Context,
                 namespace: str = ""):
        super().__init__(NODE_NAME, namespace=namespace or None, context=context)
        self.params = params
        self.child_args = child_args  # --config/--set/--mode/--namespace for each job
        self.out = out
        self.lock = threading.Lock()
        self.status = self.create_publisher(DiagnosticStatus, "job_queue/status", JOB_QOS)
        self.queue = JobQueue(self.check, self.publish_status)
        self.create_subscription(String, "job_queue/submit", self.on_submit, JOB_QOS)
        self.create_service(Trigger, "job_queue/cancel", self.on_cancel)
        self.create_service(Trigger, "job_queue/clear", self.on_clear)
        self.create_timer(0.5, self.heartbeat)
        self.stopping = threading.Event()
        self.worker = threading.Thread(target=self.work, name="job_queue", daemon=True)
        self.worker.start()
        self.get_logger().info(f"job queue ready: jobs to {out}")

    # -- ROS side ---------------------------------------------------------------------------
    def check(self, file: str) -> int:
        """The job's loop steps, or ValueError naming the line or entity that refuses it."""
        path = Path(file)
        p = override(self.params, **{"trajectory.kind": "job",
                                     "trajectory.job_file": str(path.resolve())})
        moves = J.load_moves(p, str(path))  # gcode/dxf/plan errors are ValueErrors
        J.plan(p, moves)
        n_steps, _ = sim.steps_for(p, J.job_law(p))
        return n_steps

    def on_submit(self, msg: String) -> None:
        with self.lock:
            entry = self.queue.submit(msg.data.strip())
        self.get_logger().info(f"job {entry.id} {entry.state}: {entry.file} {entry.result}")

    def on_cancel(self, _req: Any, res: Any) -> Any:
        with self.lock:
            res.success, res.message = self.queue.cancel()
        return res

    def on_clear(self, _req: Any, res: Any) -> Any:
        with self.lock:
            res.success, res.message = self.queue.clear()
        return res

    def publish_status(self, entry: Entry) -> None:
        msg = DiagnosticStatus()
        msg.level = LEVELS.get(entry.state, DiagnosticStatus.OK)
        msg.name = f"{self.get_namespace().rstrip('/')}/{NODE_NAME}"
        msg.hardware_id = "pmech_ros"
        msg.message = f"job {entry.id} {entry.state}: {Path(entry.file).name}" + (
            f": {entry.result}" if entry.result else "")
        values = {**entry.as_dict(), "waiting": len(self.queue.waiting)}
        msg.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.status.publish(msg)

    def heartbeat(self) -> None:
        with self.lock:
            if self.queue.running is not None:
                self.publish_status(self.queue.running)

    # -- the worker: one job at a time ------------------------------------------------------
    def work(self) -> None:
        while not self.stopping.is_set():
            with self.lock:
                entry = self.queue.start_next()
            if entry is None:
                time.sleep(0.05)
                continue
            ok, result, figures = self.run_job(entry)
            with self.lock:
                self.queue.finish(ok, result, figures)
            self.get_logger().info(f"job {entry.id} {entry.state}: {entry.result}")

    def run_job(self, entry: Entry) -> tuple[bool, str, dict[str, Any]]:
        out = self.out / f"{entry.id:03d}_{Path(entry.file).stem}"
        entry.out = str(out)
        cmd = [sys.executable, "-m", "pmech_ros.cli.main", "job", str(Path(entry.file).resolve()),
               "--cell", "--out", str(out), "--force", "--json", *self.child_args]
        out.mkdir(parents=True, exist_ok=True)
        # the summary to a file, not a pipe: a pipe that fills would stop the job
        with open(out / "job.log", "w") as log, open(out / "job.json", "w") as printed:
            # its own session: a Ctrl-C on the server's terminal reaches the server only,
            # which forwards one SIGINT (a second one would cut the cell's controlled stop)
            child = subprocess.Popen(cmd, stdout=printed, stderr=log, text=True,
                                     start_new_session=True)
            signalled = False
            while child.poll() is None:
                if self.queue.cancel_requested and not signalled:
                    child.send_signal(signal.SIGINT)  # the cell's controlled stop
                    signalled = True
                with self.lock:
                    self.queue.progress(progress_in(out / "cell" / "logs") / max(entry.steps, 1))
                time.sleep(0.1)
        try:
            summary = json.loads((out / "job.json").read_text(errors="replace"))
        except ValueError:
            summary = {}
        figures = {k: summary[k] for k in FIGURES if k in summary}
        if child.returncode == 0 and summary.get("result") == "ok":
            return True, "ok", figures
        if self.queue.cancel_requested:
            return False, "canceled: stopped under control (the bag so far is in " \
                          f"{out / 'cell' / 'bag'})", figures
        tail = (out / "job.log").read_text(errors="replace").strip().splitlines()
        return False, summary.get("result") or (tail[-1] if tail else
                                                f"exit code {child.returncode}"), figures

    def shutdown(self) -> None:
        """Cancel what runs, drop what waits, wait for the cell to end."""
        with self.lock:
            self.queue.clear()
            self.queue.cancel()
        self.stopping.set()
        self.worker.join(timeout=60.0)


def serve(params: Params, child_args: list[str], out: Path, namespace: str = "") -> None:
    """Run the queue until SIGINT or SIGTERM (then the running job stops under control)."""
    localhost_here()
    context = Context()
    rclpy.init(args=[], context=context)
    node = JobQueueNode(params, child_args, out, context, namespace)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    # SIGTERM too; and SIGINT even when started in a script's background (which leaves it
    # ignored): the running job must stop under control either way
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        while context.ok():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        node.get_logger().info("job queue: stopping (the running job stops under control)")
        stopper = threading.Thread(target=node.shutdown)
        stopper.start()
        while stopper.is_alive():  # keep answering and publishing while the job stops
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
