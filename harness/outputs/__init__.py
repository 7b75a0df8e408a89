"""Outputs: CSV/JSON files, plots, and (later) the MAVLink stream."""
