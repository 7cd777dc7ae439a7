"""Exports of a scenario for other tools: the controller as an FMU, the closed loop as an SSP."""
