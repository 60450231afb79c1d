"""Names and plumbing every icl-ros package shares: topic names, process helpers (core/) and ROS node helpers (ros/)."""
