"""pmech_ros: a five-bar (RR-RR) laser-beam steering mechanism on ROS 2 Jazzy."""

__version__ = "0.1.0"
