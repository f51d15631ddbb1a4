"""Dagster assets, thin: read inputs, call pbd_model/robots, write tables, return metadata."""
