"""The domain: poses, landmarks, actions, adaptation, scoring, active learning, events.

Pure Python + numpy/scipy: no file, network, Dagster or DuckDB.
"""
