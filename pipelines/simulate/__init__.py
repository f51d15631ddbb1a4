"""Simulated studies written through the store.

- `crowd_study`: a complete crowd-fixes study from the simulated crowd (`pbd_model.crowd`), with
  query selection (`pbd_model.queries`), seeds (`seeds`), the reachability oracle (`oracle`) and, when the
  2014 dataset is present, the fit to its workers (`data2014`, `validation`);
- `pbda`: the PbD+A study of scripted users (the robot side's module).
"""
