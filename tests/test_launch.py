"""launch/cell.launch.py starts what `pmech run` starts: the same executables with the same
--ros-args. No `launch` package on PyPI, so the test runs the launch file against stand-ins
of launch / launch_ros that record what it asks for (their real signatures: Node(package,
executable, output, ros_arguments), LaunchConfiguration(name).perform(context))."""

import argparse
import importlib.util
import sys
import types

from pmech_ros.cli import run
from pmech_ros.core import params as P
from tests.conftest import PAPER, ROOT


class Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def stub_modules(values):
    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return values[self.name]

    mods = {"launch": types.ModuleType("launch"), "launch.actions": types.ModuleType("a"),
            "launch.substitutions": types.ModuleType("s"), "launch_ros": types.ModuleType("r"),
            "launch_ros.actions": types.ModuleType("ra")}
    mods["launch"].LaunchDescription = Recorded
    mods["launch.actions"].DeclareLaunchArgument = Recorded
    mods["launch.actions"].OpaqueFunction = Recorded
    mods["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    mods["launch_ros.actions"].Node = Recorded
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
    return declared, opaque.kwargs["function"](context=None)


def test_the_launch_file_starts_what_pmech_run_starts(monkeypatch, tmp_path):
    values = {"config": str(PAPER), "namespace": "cell_a", "timing": "realtime",
              "out": str(tmp_path), "set": "dynamics.mass=5.0 control.zeta=0.8"}
    declared, nodes = launched(monkeypatch, values)
    assert set(declared) == set(values)
    args = argparse.Namespace(config=str(PAPER), namespace="cell_a",
                              set=["dynamics.mass=5.0", "control.zeta=0.8"])
    params = P.override(P.load_file(PAPER), **{"simulation.timing": "realtime"})
    want = [(s.executable, list(s.ros_args)) for s in run.cell_spec_of(args, params, tmp_path, 0)]
    got = [(n.kwargs["executable"], n.kwargs["ros_arguments"]) for n in nodes]
    assert got == want
    assert all(n.kwargs["package"] == "pmech_ros" for n in nodes)
    # every executable is a console script of setup.py (what ros2 launch runs)
    setup = (ROOT / "setup.py").read_text()
    assert all(f'"{exe} = pmech_ros.nodes.{exe}:main"' in setup for exe, _ in got)
    assert ("-r", "__ns:=/cell_a") in zip(got[0][1], got[0][1][1:], strict=False)


def test_the_default_config_is_found_by_name_from_any_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    from pmech_ros.cli.cell_spec import find_config
    assert find_config("paper.yaml") == PAPER.resolve()
    assert find_config("config/paper.yaml") == PAPER.resolve()
    assert not find_config("nope.yaml").exists()
