"""Scenarios, the closed loop, the trajectory record and metrics."""
