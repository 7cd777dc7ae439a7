"""The van der Pol plant of eq. (9) as a Functional Mock-up Unit (FMI 2.0 and 3.0)."""
