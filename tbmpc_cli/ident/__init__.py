"""Identification of (A, B) by problem (12), the α/β sweep and the disturbance set W."""
