"""Packaging: the SPDX license string, no `wheel` in the build requirements."""

from __future__ import annotations

import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def test_license_is_an_spdx_string_and_the_build_needs_no_wheel():
    meta = tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "BSD-3-Clause"
    assert not any(r.split(">")[0].split("=")[0].strip() == "wheel" for r in meta["build-system"]["requires"])
    assert meta["tool"]["dagster"]["module_name"] == "assets.definitions"
