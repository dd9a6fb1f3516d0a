"""The ground layer: parameters, the SMA wire model, the sensor, the plant protocol, files, signals,
columns and metrics. It imports nothing else of the project."""
