"""Figures, the static HTML report and rerun recordings, drawn from derived tables (a leaf)."""
