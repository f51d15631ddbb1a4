"""The faces of crowd-pbd, the top layer: the `pbd` command (`pbd.cli`, `pbd.commands`) and its
benchmarks (`pbd.benchmarks`, public APIs of the layers below only)."""
