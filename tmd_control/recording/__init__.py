"""Recording format: CDR codecs, rosbag2-compatible MCAP bags, run data (no ROS)."""
