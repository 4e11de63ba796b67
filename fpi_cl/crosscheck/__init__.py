"""Independent truths for `weight: physical` (issue 12), in physical units (mm, 1/mm).

analog: numpy analog Monte Carlo of the discrete physical walk (M segments, Poisson counts
of Henyey–Greenstein scatterings lumped at the joints, several placements of the joints)
and of the continuous radiative transfer equation (exponential free paths, stopped at path
length S exactly). mcx: the same case run by MCX-CL (pmcxcl, the optional `mcx` extra),
its time-resolved fluence converted to the photon density n(x_R, S) per unit volume.
study: the measured table of docs/physical.md.
"""
