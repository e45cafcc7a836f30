"""ROS 2 nodes: thin rclpy wrappers around the pure core (the only place rclpy is imported)."""
