"""Subcommands of `pbd`: one module each, discovered by `pipelines.cli`."""
