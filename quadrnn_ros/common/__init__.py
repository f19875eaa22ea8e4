"""Interface types and helpers shared by control, plant, nodes and tools (no ROS)."""
