"""The lab: references, the closed-loop simulation, rig emulation, state estimation, metrics, more robots."""
