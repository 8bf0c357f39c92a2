"""Sweeps: the sweep file, trials batched on the engine's batch axis, executors, the results
folder (results.csv, summary.md, plots)."""
