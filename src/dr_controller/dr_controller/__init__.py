"""Delayed-resonator feedback law and the dr_controller node."""
