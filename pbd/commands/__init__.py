"""Subcommands of `pbd`: one module each, discovered by `pbd.cli`."""
