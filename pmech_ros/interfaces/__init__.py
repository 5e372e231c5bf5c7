"""One definition of the wire: the topic contract, the CDR codec, the per-step layouts and the
stamp arithmetic. Pure Python (no rclpy): nodes, bag tools, benchmarks and tests all use it."""
