"""Pure core: the paper's model, design, law and analysis (no ROS)."""
