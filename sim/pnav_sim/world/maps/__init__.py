"""Maps shipped with the package (ROS map_server format); attributions in SOURCE.md."""
