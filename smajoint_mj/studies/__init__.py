"""The studies layer: sweeps, tuning, controller comparison and identification, and the one
executor they fan work out with."""
