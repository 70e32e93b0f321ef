"""ROS 2 shells: parameter schema, polled subscriptions, process life, the nodes."""
