"""Solvers of G_M for boundary conditions (the `solver:` key)."""
