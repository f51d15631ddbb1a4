"""The simulated crowd: workers who fix a seed in query scenarios like people in the 2014 GUI.

- `worker`: the editing behaviour (`simulate_fixes`), vectorised over tasks and steps, with the
  reachability oracle passed in;
- `timing`, `confidence`, `questionnaire`: time per task, stated confidence, questionnaire
  answers (the last a stated model, labelled simulated);
- `params`: every parameter in one frozen value, fitted or stated;
- `observations`: what a crowd did, as arrays (the 2014 workers or simulated ones);
- `fit`: fitting the parameters to observations; `validation`: the distances between held-out
  workers and simulated ones.
"""

from pbd_model.crowd.confidence import confidence_kind_probabilities, simulate_confidences
from pbd_model.crowd.crowd import SimulatedCrowd, simulate_crowd
from pbd_model.crowd.fit import CrowdFit, fit_parameters, worker_skill
from pbd_model.crowd.observations import CrowdObservations, StepObservations, observe_steps
from pbd_model.crowd.params import (
    ConfidenceParameters,
    CrowdParameters,
    EditParameters,
    QuestionnaireItem,
    QuestionnaireParameters,
    TimeParameters,
)
from pbd_model.crowd.questionnaire import QuestionnaireAnswers, simulate_questionnaire
from pbd_model.crowd.timing import action_switches, task_design, task_seconds
from pbd_model.crowd.validation import ValidationRow, curve_distance, validation_table
from pbd_model.crowd.worker import FixBatch, GestureKind, GestureLog, PoseOracle, SeedArrays, simulate_fixes

__all__ = [
    "ConfidenceParameters",
    "CrowdFit",
    "CrowdObservations",
    "CrowdParameters",
    "EditParameters",
    "FixBatch",
    "GestureKind",
    "GestureLog",
    "PoseOracle",
    "QuestionnaireAnswers",
    "QuestionnaireItem",
    "QuestionnaireParameters",
    "SeedArrays",
    "SimulatedCrowd",
    "StepObservations",
    "TimeParameters",
    "ValidationRow",
    "action_switches",
    "confidence_kind_probabilities",
    "curve_distance",
    "fit_parameters",
    "observe_steps",
    "simulate_confidences",
    "simulate_crowd",
    "simulate_fixes",
    "simulate_questionnaire",
    "task_design",
    "task_seconds",
    "validation_table",
    "worker_skill",
]
