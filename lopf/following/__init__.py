"""Following: motion commands from the target state, and the closed loop in the simulator."""
