"""OS runtime: fixed-rate threads with absolute deadlines, real-time scheduling (no ROS)."""
