"""`ros2 launch pmech_ros cell.launch.py [config:=paper.yaml] [namespace:=cell_a]
[timing:=lockstep|realtime] [out:=out/launch] [set:="dynamics.mass=5 ..."]`

The same cell as `pmech run`: the four nodes and the recorder, each its own process, with
the same executables, parameters, namespace and remaps (both read pmech_ros/cli/cell_spec.py;
tests/test_launch.py checks it). `pmech run` also turns the bag into summary.json; here the
bag is written to ``out``/bag and `pmech plot` / `pmech bag info` read it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "config": ("paper.yaml", "ROS params file (a path, or a name in share/pmech_ros/config)"),
    "namespace": ("", "namespace of the cell (several cells share a domain)"),
    "timing": ("lockstep", "lockstep (deterministic) or realtime (wall clock, 1 kHz)"),
    "out": ("out/launch", "folder for the bag and the plant's statistics"),
    "set": ("", "parameter overrides KEY=VALUE, space separated (as pmech --set)"),
}


def nodes(context, *args, **kwargs):
    from pathlib import Path

    from pmech_ros.cli.cell_spec import cell, find_config
    from pmech_ros.core import params as P

    def arg(name):
        return LaunchConfiguration(name).perform(context)
    config = find_config(arg("config"))
    sets = arg("set").split()
    params = P.override(P.load_file(config), **{"simulation.timing": arg("timing")})
    out = Path(arg("out")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    return [Node(package="pmech_ros", executable=spec.executable, output="screen",
                 ros_arguments=list(spec.ros_args))
            for spec in cell(config, params, out, sets, arg("namespace"))]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()] + [OpaqueFunction(function=nodes)])
