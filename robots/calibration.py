"""The one constant fitted where the 2014 crowd-PbD data meets the PR2 model: the torso height.

The 2014 study (pr2_pbd, branch `da`) recorded, for every base-relative arm state, the seven joint
angles (`joint_pose`) and the pose of `{r,l}_wrist_roll_link` in `base_link` (`ee_pose`). The
PR2's torso lift joint is not in the record. With the example-robot-data `pr2.urdf`, the torso
moves the arm along base_link's z only, so FK at torso 0 differs from the record by a pure z
offset: the torso height. `fit_torso_lift` takes the median of that offset over all states.

Fitted value (all 7,606 base-relative arm states of all bags: seed, experiment1..34, both arms;
`tests/robots/test_calibration_2014.py` re-fits it): 0.0115071 m. With it, FK of the recorded
joint angles reproduces the recorded `ee_pose` with median errors of 2e-16 m and 8e-16 rad; 94 %
of the states match to within 2 mm. Of the others, about 1 % fit a torso of 0.0096 m instead;
the rest have `ee_pose` and `joint_pose` that disagree by more than a torso offset (presumably
read at different instants). It is used wherever 2014 data
meets the robot: it is the default torso value of `robots.load_robot("pr2")`.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from pbd_model.errors import ValidationError

__all__ = ["PR2_TORSO_LIFT_M", "fit_torso_lift"]

PR2_TORSO_LIFT_M: Final = 0.01150710874972638  # [m] torso_lift_joint during the 2014 study


def fit_torso_lift(recorded_z: ArrayLike, fk_z_at_torso_zero: ArrayLike) -> float:
    """The torso height [m] that best explains recorded end-effector heights.

    Args:
        recorded_z: (N,) z [m] of the recorded end-effector poses in base_link.
        fk_z_at_torso_zero: (N,) z [m] of FK of the recorded joint angles with the torso at 0.

    Returns:
        The median of the differences (robust to the few states recorded inconsistently).

    Raises:
        ValidationError: empty or mismatched inputs, or non-finite values.
    """
    a = np.asarray(recorded_z, dtype=np.float64).ravel()
    b = np.asarray(fk_z_at_torso_zero, dtype=np.float64).ravel()
    problems: list[tuple[str, object, str]] = []
    if a.size == 0 or a.shape != b.shape:
        problems.append(("shapes", (a.shape, b.shape), "expected two equal, non-empty (N,) arrays"))
    elif not (np.isfinite(a).all() and np.isfinite(b).all()):
        problems.append(("values", "non-finite", "must be finite"))
    if problems:
        raise ValidationError.from_problems("torso fit", problems)
    return float(np.median(a - b))
