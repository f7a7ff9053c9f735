"""Tuning, spectrum, correction, the supervisor state machine and the dr-* tools."""
