"""Fixed-point (Q-format, integer) backend of the control step; see docs/fixed_point.md."""
