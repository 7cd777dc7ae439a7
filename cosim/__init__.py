"""Co-simulation master: steps a plant FMU at a fixed rate and closes the loop
with the fixed-point-transformation controller of :mod:`fpt_controller`."""
