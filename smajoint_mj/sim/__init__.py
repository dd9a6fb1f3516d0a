"""The simulation layer: the MJCF model with the SMA wires on its tendons, both stepping schemes and
the simulated plant."""
