"""The simulated track and reader (thesis §4.2): radio model, motion, scenes, SimScanner."""
