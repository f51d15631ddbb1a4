"""Colours and sizes of a recording, as the crowd-fixes GUI drew them.

Right-arm steps go from yellow (first) to red (last), left-arm steps from light blue to dark blue,
unreachable steps are grey; a thin grey line joins consecutive steps, a thick green line joins a
landmark-relative step to its landmark; landmarks are semi-transparent green boxes on a thin dark
grey table.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from dashboards.recordings.scene import Arm

__all__ = [
    "GREY_UNREACHABLE",
    "LANDMARK_GREEN",
    "LANDMARK_LINK_GREEN",
    "PATH_GREY",
    "TABLE_DARK_GREY",
    "step_colours",
]

RGBA = tuple[int, int, int, int]

GREY_UNREACHABLE: Final[RGBA] = (128, 128, 128, 255)
PATH_GREY: Final[RGBA] = (160, 160, 160, 255)
LANDMARK_GREEN: Final[RGBA] = (40, 200, 60, 90)  # alpha 90/255: semi-transparent
LANDMARK_LINK_GREEN: Final[RGBA] = (40, 200, 60, 255)
TABLE_DARK_GREY: Final[RGBA] = (64, 64, 64, 255)
CURRENT_STEP_WHITE: Final[RGBA] = (255, 255, 255, 255)

# First and last colour of each arm's ramp (RGB).
_RAMP: Final[dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]]] = {
    "right": ((255, 255, 0), (255, 0, 0)),  # yellow -> red
    "left": ((173, 216, 230), (0, 0, 139)),  # light blue -> dark blue
}

STEP_RADIUS_M: Final = 0.012  # [m] marker point
PATH_RADIUS_M: Final = 0.002  # [m] thin grey line
LANDMARK_LINK_RADIUS_M: Final = 0.006  # [m] thick green line
AXIS_LENGTH_M: Final = 0.05  # [m] step axes
AXIS_RADIUS_M: Final = 0.002  # [m]


def step_colours(arm: Arm, reachable: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """(n, 4) RGBA of one arm's n steps in order: the arm's ramp, grey where unreachable.

    The ramp position of step k is k / (n - 1) (a single step takes the first colour), so the
    colour encodes the step's place in the sequence whether or not its neighbours are reachable.
    """
    reachable = np.asarray(reachable, dtype=bool)
    n = reachable.shape[-1]
    first, last = (np.asarray(c, dtype=np.float64) for c in _RAMP[arm])
    t = np.linspace(0.0, 1.0, n) if n > 1 else np.zeros(n)
    rgb = np.rint(first + (last - first) * t[:, None]).astype(np.uint8)
    rgba = np.concatenate([rgb, np.full((n, 1), 255, dtype=np.uint8)], axis=1)
    out = np.broadcast_to(rgba, (*reachable.shape, 4)).copy()
    out[~reachable] = GREY_UNREACHABLE
    return out
