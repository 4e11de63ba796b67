"""`fpi-cl validate`: studies against quadrature and between methods, and their report."""
