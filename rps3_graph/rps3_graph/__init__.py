"""rps3_graph: the graph's plumbing on rclpy (see README.md). ``run`` imports no rclpy: the
launcher and the bag analysis take the run's configuration from it."""
