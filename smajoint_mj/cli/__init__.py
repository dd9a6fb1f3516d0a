"""The ``smajoint`` command line: one module per group of commands; the top layer."""
