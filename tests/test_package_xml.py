"""package.xml declares what the code imports: at run time (pmech_ros/) as exec_depend, in
the tests as test_depend (or exec_depend), by rosdep key; so `rosdep install` on a native
Jazzy brings everything (the Python `mcap` library came in only through a test run before)."""

import ast
import sys
import xml.etree.ElementTree as ET

from tests.conftest import ROOT

# import name -> rosdep key (ROS packages are their own key)
KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml",
        "matplotlib": "python3-matplotlib-pmech-pip",
        "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
        "rosbags": "python3-rosbags-pip", "hypothesis": "python3-hypothesis",
        "pytest": "python3-pytest", "scipy": "python3-scipy", "ezdxf": "python3-ezdxf-pmech-pip",
        "distributed": "python3-dask-distributed-pmech-pip",
        "canopen": "python3-canopen-pmech-pip"}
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


# Ubuntu noble's (24.04, the Jazzy platform) version of each distribution key package.xml
# names; a key whose noble package is too old for requirements.txt is a pip key instead
NOBLE = {"python3-numpy": "1.26.4", "python3-yaml": "6.0.1", "python3-scipy": "1.11.4",
         "python3-pytest": "7.4.4", "python3-hypothesis": "6.98.15",
         "python3-matplotlib": "3.6.3", "python3-ezdxf": "1.1.3"}
PIP_KEYS_OF_ROSDISTRO = {"mcap-ros2-support": "mcap-ros2-support",
                         "python3-rosbags-pip": "rosbags"}


def _version(text):
    return tuple(int(part) for part in text.split("."))


def _requirements():
    """requirements.txt as {name: (operator, version)} (it uses >= and == only)."""
    out = {}
    for line in (ROOT / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        for op in (">=", "=="):
            if op in line:
                name, version = line.split(op)
                out[name.split("[")[0].strip().lower()] = (op, version.strip())
        if line and not any(op in line for op in (">=", "==")):
            out[line.lower()] = (">=", "0")
    return out


def _accepts(requirement, version):
    op, wanted = requirement
    return _version(version) >= _version(wanted) if op == ">=" else version == wanted


def test_every_key_resolves_to_a_version_requirements_txt_accepts():
    import yaml
    wanted = _requirements()
    own = yaml.safe_load((ROOT / "resource" / "rosdep.yaml").read_text())
    for k in declared("exec_depend", "test_depend"):
        if k in ROS:
            continue
        if k in own:  # our pip key: the same requirement as requirements.txt
            for platform in ("ubuntu", "debian"):
                for pkg in own[k][platform]["pip"]["packages"]:
                    op = ">=" if ">=" in pkg else "=="
                    name, version = pkg.split(op)
                    assert wanted[name.split("[")[0]] == (op, version), (k, platform, pkg)
            continue
        if k in PIP_KEYS_OF_ROSDISTRO:
            assert PIP_KEYS_OF_ROSDISTRO[k] in wanted, k
            continue
        name = k.removeprefix("python3-").replace("yaml", "pyyaml")
        assert k in NOBLE, f"{k}: which version does noble ship?"
        assert _accepts(wanted[name], NOBLE[k]), (k, NOBLE[k], wanted[name])
    # and the keys given up for pip keys are still too old (else use the distribution's)
    for k, pip_key in (("python3-matplotlib", "python3-matplotlib-pmech-pip"),
                       ("python3-ezdxf", "python3-ezdxf-pmech-pip")):
        assert not _accepts(wanted[k.removeprefix("python3-")], NOBLE[k]) and pip_key in own
