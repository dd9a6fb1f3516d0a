"""The output layer: run folders (CSV, summary, figures), offscreen rendering and rerun logging."""
