"""The data platform: the event store, the Dagster definitions and the `pbd` command."""
