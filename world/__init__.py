"""The world: kinematics, sensing, radio channel, safety record, the in-process
simulator and the CLI."""
