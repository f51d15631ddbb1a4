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

Recorded joints and the soft limits (`RECORDED_SOFT_LIMIT_TOLERANCE_RAD`). The 2014 system
solved IK inside the safety controller's soft limits, and the real PR2 holds its joints there
with a position spring (`k_position` 20-100), not a hard stop, so a hand-guided demonstration can
rest a little beyond. Of the 5,973 recorded configurations per arm (every bag, seed and fixes;
a fix keeps its seed's recorded `joint_pose`), none of the right arm's and the left arm's of six
steps of seed 3 lie beyond a soft limit (each copied into every fix of seed 3): step 0 at
`l_wrist_flex_joint` -1.99446 (soft lower -1.994: 0.46 mrad beyond) and steps 1, 3, 4, 6, 9 at
`l_shoulder_lift_joint` -0.35724, -0.35411, -0.35479, -0.35572, -0.35360 (soft lower -0.3536:
3.64, 0.51, 1.19, 2.12, 0.002 mrad beyond). None is beyond a hard limit, and FK of every one is
reachable under the soft limits (another configuration, inside them, gives the pose within
tolerance). The tolerance for recorded joints is 5 mrad: the largest excess seen, 3.6 mrad,
rounded up (`tests/robots/test_calibration_2014.py` recomputes the list).
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import ArrayLike

from pbd_model.errors import ValidationError

__all__ = ["PR2_TORSO_LIFT_M", "RECORDED_SOFT_LIMIT_TOLERANCE_RAD", "fit_torso_lift"]

PR2_TORSO_LIFT_M: Final = 0.01150710874972638  # [m] torso_lift_joint during the 2014 study
# [rad] how far beyond a soft limit a recorded 2014 joint angle may lie (largest seen: 3.6 mrad)
RECORDED_SOFT_LIMIT_TOLERANCE_RAD: Final = 0.005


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
