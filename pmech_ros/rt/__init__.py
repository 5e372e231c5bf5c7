"""Real-time helpers with no rclpy: the SCHED_FIFO guard, the latency histogram, per-process
CPU and memory from /proc, garbage-collector taming, and the ROS environment every process
the project starts runs with."""
