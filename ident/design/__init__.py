"""Excitation design: periodic Fourier trajectories for identification runs, optimised under
the rig's limits for the information they carry about the base parameters."""
