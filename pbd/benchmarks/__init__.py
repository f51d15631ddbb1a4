"""The benchmark harness behind `pbd bench`: one module per hot path, discovered by `pbd.cli`.

Every benchmark prints its figures and the ratio against a baseline measured in the same run;
with `--json` its last line is one JSON object.
"""
