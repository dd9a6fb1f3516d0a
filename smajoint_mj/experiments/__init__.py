"""The experiments layer: the experiment record, the paper's experiments, the loop that runs a
controller on any plant, and the runner on a board."""
