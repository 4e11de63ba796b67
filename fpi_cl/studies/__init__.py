"""Studies built on the solvers: validation, perturbation diagnostics, the benchmark and
the random-flight identity."""
