"""package.xml declares what the code imports: at run time (pmech_ros/) as exec_depend, in
the tests as test_depend (or exec_depend), by rosdep key; so `rosdep install` on a native
Jazzy brings everything (the Python `mcap` library came in only through a test run before)."""

import ast
import sys
import xml.etree.ElementTree as ET

from tests.conftest import ROOT

# import name -> rosdep key (ROS packages are their own key)
KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
        "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
        "rosbags": "python3-rosbags-pip", "hypothesis": "python3-hypothesis",
        "pytest": "python3-pytest", "scipy": "python3-scipy", "ezdxf": "python3-ezdxf"}
ROS = {"rclpy", "builtin_interfaces", "sensor_msgs", "std_msgs", "geometry_msgs",
       "diagnostic_msgs", "visualization_msgs", "rosgraph_msgs", "rcl_interfaces",
       "lifecycle_msgs", "std_srvs", "ament_index_python", "launch", "launch_ros",
       "trajectory_msgs"}
OWN = {"pmech_ros", "tests"}


def imported(folder):
    """Top-level names of every import in the .py files under ``folder`` (lazy ones too)."""
    names = set()
    for f in (ROOT / folder).rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in OWN}


def declared(*tags):
    root = ET.parse(ROOT / "package.xml").getroot()
    return {e.text.strip() for t in tags for e in root.iter(t)}


def key(name):
    assert name in KEYS or name in ROS, f"no rosdep key known for the import '{name}'"
    return KEYS.get(name, name)


def test_runtime_imports_are_exec_depends():
    runtime = imported("pmech_ros") | imported("launch")
    missing = sorted({key(n) for n in runtime} - declared("exec_depend"))
    assert not missing, f"package.xml lacks <exec_depend> {missing}"


def test_test_imports_are_declared():
    missing = sorted({key(n) for n in imported("tests")}
                     - declared("exec_depend", "test_depend"))
    assert not missing, f"package.xml lacks <test_depend> {missing}"


def test_nothing_declared_that_nothing_imports():
    used = {key(n) for n in imported("pmech_ros") | imported("launch") | imported("tests")}
    extra = sorted(declared("exec_depend", "test_depend") - used)
    assert not extra, f"package.xml declares {extra}, which no code imports"
