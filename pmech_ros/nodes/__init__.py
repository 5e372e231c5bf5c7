"""The cell's rclpy nodes (thin adapters over pmech_ros.core)."""

# what a node logs when its work is done and only the ROS teardown is left (the launcher
# looks for it in a node's log: a node killed in its teardown has lost nothing)
TEARDOWN_MARK = "work done, tearing down"
