"""The model: boundary conditions, the generator plan, weights, media and log-space records.

Pure numpy; no OpenCL. The numpy reference (fpi_cl.reference) builds on this and nothing else."""
