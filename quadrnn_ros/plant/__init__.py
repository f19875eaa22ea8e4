"""What stands in for the drone: rigid body, rotors, DJI autopilot emulation, sensors, wind."""
