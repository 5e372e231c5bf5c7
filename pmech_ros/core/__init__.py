"""The pure numpy core (no rclpy): every node, CLI command and test shares it."""
