"""Exports of the controller and of co-simulation setups to other tools."""
