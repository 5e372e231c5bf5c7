"""ament_python package: `colcon build` on a native Jazzy install, `pip install -e .` here."""

from glob import glob
from os.path import isfile

from setuptools import find_packages, setup

package_name = "pmech_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["tests"]),
    # the simulated CiA 402 drive's EDS file (drivers/canopen_sim.py reads it beside itself)
    package_data={package_name: ["drivers/eds/*.eds"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", [f for f in glob("config/*") if isfile(f)]),
        ("share/" + package_name + "/config/jobs", glob("config/jobs/*")),
        ("share/" + package_name + "/msg_docs", glob("msg_docs/*")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    # PyPI dependencies live in requirements.txt (make setup); on a native install rclpy and the
    # message packages come from the ROS distribution, so nothing is required here.
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pmech developers",
    maintainer_email="dev@pmech.invalid",
    description="Five-bar laser-beam steering mechanism: simulation and control on ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "pmech = pmech_ros.cli.main:main",
            "trajectory_node = pmech_ros.nodes.trajectory_node:main",
            "controller_node = pmech_ros.nodes.controller_node:main",
            "supervisor_node = pmech_ros.nodes.supervisor_node:main",
            "plant_node = pmech_ros.nodes.plant_node:main",
            "recorder_node = pmech_ros.nodes.recorder_node:main",
            "markers_node = pmech_ros.nodes.markers_node:main",
            "loop_container = pmech_ros.nodes.loop_container:main",
            "lifecycle_manager = pmech_ros.nodes.manager:main",
            "drive_driver = pmech_ros.drivers.driver_node:main",
            "job_queue_node = pmech_ros.cli.job:queue_main",
        ],
        # in-process drives for `pmech run --driver NAME` (drivers/registry.py)
        "pmech_ros.drives": ["sim = pmech_ros.drivers.simulated:SimulatedDrives",
                             "canopen = pmech_ros.drivers.canopen_drives:CanopenDrives"],
    },
)
