"""The virtual robot: world, sensors, motors, drives and a virtual Jetson."""
