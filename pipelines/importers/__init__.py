"""Importers: external study data turned into events (one subpackage per source)."""

__all__: list[str] = []
