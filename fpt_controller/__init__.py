"""Fixed-point-transformation horizon optimiser and adaptive tracker (pure numpy/scipy)."""
