"""launch/cell.launch.py starts what `pmech run` starts: the same executables with the same
--ros-args. No `launch` package on PyPI, so the test runs the launch file against stand-ins
of launch / launch_ros that record what it asks for (their real signatures: Node(package,
executable, output, ros_arguments), LaunchConfiguration(name).perform(context))."""

import argparse
import importlib.util
import sys
import types

import pytest

from pmech_ros.cli import run
from pmech_ros.core import params as P
from tests.conftest import PAPER, ROOT


class Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Node(Recorded):
    pass


class LifecycleNode(Node):
    """launch_ros's (jazzy): name= and namespace= are required keywords."""

    def __init__(self, *, name, namespace, **kwargs):
        super().__init__(name=name, namespace=namespace, **kwargs)


class EmitEvent(Recorded):
    pass


class ExecuteProcess(Recorded):
    """launch's (jazzy): cmd= the command line, output= where it goes."""


class RegisterEventHandler(Recorded):
    pass


class OnStateTransition(Recorded):
    pass


class ChangeState(Recorded):
    pass


def stub_modules(values):
    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return values[self.name]

    names = ("launch", "launch.actions", "launch.events", "launch.substitutions", "launch_ros",
             "launch_ros.actions", "launch_ros.event_handlers", "launch_ros.events",
             "launch_ros.events.lifecycle")
    mods = {n: types.ModuleType(n) for n in names}
    mods["launch"].LaunchDescription = Recorded
    mods["launch.actions"].DeclareLaunchArgument = Recorded
    mods["launch.actions"].OpaqueFunction = Recorded
    mods["launch.actions"].EmitEvent = EmitEvent
    mods["launch.actions"].ExecuteProcess = ExecuteProcess
    mods["launch.actions"].RegisterEventHandler = RegisterEventHandler
    mods["launch.events"].matches_action = lambda action: action  # the matcher names it
    mods["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    mods["launch_ros.actions"].Node = Node
    mods["launch_ros.actions"].LifecycleNode = LifecycleNode
    mods["launch_ros.event_handlers"].OnStateTransition = OnStateTransition
    mods["launch_ros.events.lifecycle"].ChangeState = ChangeState
    return mods


def launched(monkeypatch, values):
    for name, mod in stub_modules(values).items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("cell_launch", ROOT / "launch" / "cell.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    desc = module.generate_launch_description()
    declared = {a.args[0] if a.args else a.kwargs["name"]: a.kwargs["default_value"]
                for a in desc.args[0] if "default_value" in a.kwargs}
    opaque = [a for a in desc.args[0] if "function" in a.kwargs][0]
    actions = opaque.kwargs["function"](context=None)
    return declared, [a for a in actions if isinstance(a, Node)], \
        [a for a in actions if not isinstance(a, Node)]


def transitions(events, start):
    """Play the launch file's lifecycle events as launch would: each requested transition
    takes its node through its transition states, whose events fire the matching handlers.
    Returns the transitions requested, in order (node name, transition id)."""
    from lifecycle_msgs.msg import Transition
    steps = {Transition.TRANSITION_CONFIGURE: ("unconfigured", "configuring", "inactive"),
             Transition.TRANSITION_ACTIVATE: ("inactive", "activating", "active"),
             Transition.TRANSITION_DEACTIVATE: ("active", "deactivating", "inactive")}
    handlers = [(a.args[0] if a.args else a.kwargs["event_handler"]).kwargs for a in events
                if isinstance(a, RegisterEventHandler)]
    queue = [(e.kwargs["event"].kwargs["lifecycle_node_matcher"],
              e.kwargs["event"].kwargs["transition_id"]) for e in start]
    done = []
    while queue:
        node, tid = queue.pop(0)
        done.append((node.kwargs["name"], tid))
        a, b, c = steps[tid]
        for start_state, goal_state in ((a, b), (b, c)):
            for h in handlers:
                if h["target_lifecycle_node"] is node and h.get("start_state", start_state) \
                        == start_state and h.get("goal_state", goal_state) == goal_state:
                    queue += [(e.kwargs["event"].kwargs["lifecycle_node_matcher"],
                               e.kwargs["event"].kwargs["transition_id"])
                              for e in h["entities"]]
    return done


@pytest.mark.parametrize("layout", ["composed", "separate"])
def test_the_launch_file_starts_what_pmech_run_starts(monkeypatch, tmp_path, layout):
    values = {"config": str(PAPER), "namespace": "cell_a", "timing": "realtime",
              "out": str(tmp_path), "set": "dynamics.mass=5.0 control.zeta=0.8",
              "processes": layout, "driver": "sim", "driver_node": "drive_driver",
              "loop_cpus": "auto", "markers": "false", "job_queue": "false"}
    declared, nodes, _ = launched(monkeypatch, values)
    assert set(declared) == set(values) and declared["processes"] == "composed"
    assert declared["driver"] == "sim"
    args = argparse.Namespace(config=str(PAPER), namespace="cell_a",
                              set=["dynamics.mass=5.0", "control.zeta=0.8"], processes=layout)
    params = P.override(P.load_file(PAPER), **{"simulation.timing": "realtime"})
    want = [(s.executable, list(s.arguments), list(s.ros_args))
            for s in run.cell_spec_of(args, params, tmp_path, 0)]
    got = [(n.kwargs["executable"], n.kwargs.get("arguments", []), n.kwargs["ros_arguments"])
           for n in nodes if n.kwargs["executable"] != "lifecycle_manager"]
    assert got == want
    assert all(n.kwargs["package"] == "pmech_ros" for n in nodes)
    assert not any("prefix" in n.kwargs for n in nodes)  # a simulated cell: not pinned
    # every executable is a console script of setup.py (what ros2 launch runs)
    setup = (ROOT / "setup.py").read_text()
    exes = [n.kwargs["executable"] for n in nodes]
    assert all(f'"{exe} = pmech_ros.nodes.' in setup for exe in exes)
    assert ("-r", "__ns:=/cell_a") in zip(got[0][2], got[0][2][1:], strict=False)
    lifecycle = {n.kwargs["name"]: n.kwargs["namespace"] for n in nodes
                 if isinstance(n, LifecycleNode)}
    if layout == "separate":
        assert lifecycle == {"supervisor_node": "cell_a", "plant_node": "cell_a"}
        assert "lifecycle_manager" not in exes
    else:  # the managed nodes are in the container; the manager process brings them up
        assert lifecycle == {}
        assert exes.count("loop_container") == 1 and exes.count("lifecycle_manager") == 1
        manager = [n for n in nodes if n.kwargs["executable"] == "lifecycle_manager"][0]
        assert manager.kwargs["arguments"][:2] == ["--namespace", "cell_a"]
        container = [w for w in want if w[0] == "loop_container"][0]
        assert container[1][0] == "trajectory_node" and "autostart:=false" in container[1]


@pytest.mark.parametrize("layout,name", [("composed", "topic"), ("separate", "topic"),
                                         ("composed", "external")])
def test_the_launch_file_with_an_external_driver_starts_what_pmech_run_does(monkeypatch,
                                                                             tmp_path, layout,
                                                                             name):
    """driver:=topic (external: its former name): no plant; the lifecycle_manager brings the
    driver up after the cell, in either layout, waiting for every process that listens to
    joint_states."""
    from pmech_ros.rt.affinity import allowed, cpu_list
    cpus = allowed()
    if len(cpus) < 2:
        pytest.skip("one CPU: nothing to place")
    values = {"config": str(PAPER), "namespace": "", "timing": "realtime",
              "out": str(tmp_path), "set": "", "processes": layout, "driver": name,
              "driver_node": "vendor_drives", "loop_cpus": str(min(cpus)),
              "markers": "false", "job_queue": "false"}
    _, nodes, events = launched(monkeypatch, values)
    args = argparse.Namespace(config=str(PAPER), namespace="", set=[], processes=layout,
                              driver=name)
    params = P.override(P.load_file(PAPER), **{"simulation.timing": "realtime"})
    specs = run.cell_spec_of(args, params, tmp_path, 0)
    want = [(s.executable, list(s.arguments), list(s.ros_args)) for s in specs]
    got = [(n.kwargs["executable"], n.kwargs.get("arguments", []), n.kwargs["ros_arguments"])
           for n in nodes if n.kwargs["executable"] != "lifecycle_manager"]
    assert got == want
    assert not any("plant_node" in s.holds for s in specs)
    # placed as pmech run places them (the loop on the first CPU here, the others on the
    # rest)
    rest = f"taskset -c {cpu_list(cpus - {min(cpus)})}"
    for n, s in zip([n for n in nodes if n.kwargs["executable"] != "lifecycle_manager"],
                    specs, strict=True):
        loop = bool(set(s.holds) & {"trajectory_node", "controller_node", "supervisor_node"})
        assert n.kwargs["prefix"] == (f"taskset -c {min(cpus)}" if loop else rest), s.holds
    assert [n.kwargs["prefix"] for n in nodes
            if n.kwargs["executable"] == "lifecycle_manager"] == [rest]
    assert all("supervisor.watch_drive_echo:=true" in s.ros_args for s in specs)
    manager = [n for n in nodes if n.kwargs["executable"] == "lifecycle_manager"]
    assert len(manager) == 1 and not events  # no launch_ros lifecycle events: the manager's
    listeners = {"composed": "2", "separate": "4"}[layout]
    assert manager[0].kwargs["arguments"][-4:] == ["--driver", "vendor_drives", "--listeners",
                                                  listeners]


def test_the_launch_file_brings_the_lifecycle_nodes_up_as_pmech_run_does(monkeypatch, tmp_path):
    from lifecycle_msgs.msg import Transition

    from pmech_ros.nodes.manager import MANAGED
    values = {"config": str(PAPER), "namespace": "", "timing": "lockstep",
              "out": str(tmp_path), "set": "", "processes": "separate", "driver": "sim",
              "driver_node": "drive_driver", "loop_cpus": "auto", "markers": "false",
              "job_queue": "false"}
    _, nodes, events = launched(monkeypatch, values)
    start = [e for e in events if isinstance(e, EmitEvent)]
    configure, activate = Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE
    # pmech run's manager: configure, activate, in MANAGED's order (the supervisor first)
    assert MANAGED == ("supervisor_node", "plant_node")
    assert transitions(events, start) == [("supervisor_node", configure),
                                          ("supervisor_node", activate),
                                          ("plant_node", configure), ("plant_node", activate)]
    # a later deactivate (the controlled stop) is not undone by the bring-up's handlers
    supervisor = [n for n in nodes if n.kwargs.get("name") == "supervisor_node"][0]
    stop = EmitEvent(event=ChangeState(lifecycle_node_matcher=supervisor,
                                       transition_id=Transition.TRANSITION_DEACTIVATE))
    assert transitions(events, [stop]) == [("supervisor_node",
                                            Transition.TRANSITION_DEACTIVATE)]
    # both are started unconfigured, as pmech run starts them
    for n in nodes:
        managed = n.kwargs["executable"] in MANAGED
        assert ("autostart:=false" in n.kwargs["ros_arguments"]) == managed


def test_the_default_config_is_found_by_name_from_any_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    from pmech_ros.cli.cell_spec import find_config
    assert find_config("paper.yaml") == PAPER.resolve()
    assert find_config("config/paper.yaml") == PAPER.resolve()
    assert not find_config("nope.yaml").exists()


def test_the_launch_file_adds_the_markers_node_or_serves_the_job_queue(monkeypatch, tmp_path):
    from pmech_ros.cli.cell_spec import common_ros_args
    values = {"config": str(PAPER), "namespace": "cell_a", "timing": "lockstep",
              "out": str(tmp_path), "set": "dynamics.mass=5.0", "processes": "composed",
              "driver": "sim", "driver_node": "drive_driver", "loop_cpus": "auto",
              "markers": "true", "job_queue": "false"}
    _, nodes, _ = launched(monkeypatch, values)
    markers = [n for n in nodes if n.kwargs["executable"] == "markers_node"]
    params = P.override(P.load_file(PAPER), **{"simulation.timing": "lockstep"})
    assert len(markers) == 1 and markers[0].kwargs["ros_arguments"] == common_ros_args(
        PAPER.resolve(), params, ["dynamics.mass=5.0"], "cell_a")
    assert '"markers_node = pmech_ros.nodes.' in (ROOT / "setup.py").read_text()
    # the queue instead of one run: it brings the cell up for each job, with these settings
    _, nodes, events = launched(monkeypatch, dict(values, job_queue="true"))
    assert [n.kwargs["executable"] for n in nodes] == ["job_queue_node"] and not events
    args = nodes[0].kwargs["arguments"]
    assert args == ["--config", str(PAPER.resolve()), "--set", "dynamics.mass=5.0", "--mode",
                    "lockstep", "--out", str(tmp_path.resolve()), "--namespace", "cell_a"]
    from pmech_ros.cli.main import build_parser
    parsed = build_parser().parse_args(["job", "--serve", *args])  # what the script runs
    assert parsed.serve and parsed.namespace == "cell_a" and parsed.mode == "lockstep"
    with pytest.raises(ValueError, match="markers:=yes: expected true or false"):
        launched(monkeypatch, dict(values, markers="yes"))


@pytest.mark.parametrize("driver", ["canopen", "sim_copy:SimulatedDrives"])
def test_the_launch_file_hosts_in_process_drives_as_pmech_run_does(monkeypatch, tmp_path,
                                                                   driver):
    """driver:=canopen (or any hosted DriveHardware): one process, `pmech run --driver ...`
    with the launch's config, overrides and output; no ROS node of the cell."""
    if ":" in driver:  # a vendor's class by its path (importable: registry.is_hardware_spec)
        driver = "pmech_ros.drivers.simulated:SimulatedDrives"
    values = {"config": str(PAPER), "namespace": "", "timing": "lockstep",
              "out": str(tmp_path / "o"), "set": "dynamics.mass=5", "processes": "composed",
              "driver": driver, "driver_node": "drive_driver", "loop_cpus": "auto",
              "markers": "false", "job_queue": "false"}
    _, nodes, others = launched(monkeypatch, values)
    assert nodes == []
    (proc,) = others
    assert isinstance(proc, ExecuteProcess)
    assert proc.kwargs["cmd"] == ["pmech", "run", "--config", str(PAPER), "--driver", driver,
                                  "--out", str((tmp_path / "o").resolve()), "--force",
                                  "--quiet", "--set", "dynamics.mass=5"]
    # the same command line is one pmech run takes
    from pmech_ros.cli.main import build_parser
    args = build_parser().parse_args(proc.kwargs["cmd"][1:])
    assert run.driver_of(args) == driver and run.layout_of(args) == "loop"
