// Colours and sizes of the crowd task's 3D view, as the 2014 GUI drew them (crowd-fixes paper,
// Fig. 3). The same values as the rerun recordings' dashboards/recordings/style.py, so a step
// looks the same in the browser and in a recording.

/** Right-arm steps: yellow (first) -> red (last); left-arm steps: light blue -> dark blue. */
export const RAMP = Object.freeze({
  right: [[255, 255, 0], [255, 0, 0]],
  left: [[173, 216, 230], [0, 0, 139]],
});
export const GREY_UNREACHABLE = 0x808080; // (128, 128, 128)
export const PATH_GREY = 0xa0a0a0; // (160, 160, 160): thin line between consecutive steps
export const LANDMARK_GREEN = 0x28c83c; // (40, 200, 60)
export const LANDMARK_OPACITY = 90 / 255; // semi-transparent boxes
export const LANDMARK_LINK_GREEN = 0x28c83c; // thick line from a landmark-relative step
export const TABLE_DARK_GREY = 0x404040; // (64, 64, 64)
export const HOVER_WHITE = 0xffffff;
export const SELECTED_OUTLINE = 0x00e5ff; // the selected marker's tool-point ring
export const BACKGROUND = 0xe8e8e8;

export const PATH_RADIUS_M = 0.002; // [m] thin grey line
export const LANDMARK_LINK_RADIUS_M = 0.006; // [m] thick green line
export const TABLE_THICKNESS_M = 0.02; // [m] thin surface, its top at the table height
export const TOOL_POINT_RADIUS_M = 0.008; // [m] sphere at the tool point

/**
 * Labels keep their size on screen whatever the zoom (fractions of the view's height): index
 * labels fan out in eight directions around their marker (paper, GUI), the reason tag under it.
 */
export const LABEL_SCREEN = 0.028; // index label height
export const LABEL_FAN_SCREEN = 0.045; // a label's distance from its marker's tool point
export const REASON_SCREEN = 0.022; // unreachable reason tag height
export const LANDMARK_LABEL_SCREEN = 0.026;

/**
 * Parallel grippers to scale, relative to the arm's end-effector frame (x: approach, y: closing),
 * the values of robots/executor.py's GripperModel: the tool point between the finger pads is
 * `toolOffset` ahead of the end-effector origin, the palm `fingerDepth` behind it, the tips
 * `tipBeyond` ahead of it; `maxOpening` is the open fingers' gap [m]. Finger and palm thickness
 * are drawn sizes (not in the model).
 */
export const GRIPPERS = Object.freeze({
  pr2: { toolOffset: 0.18, maxOpening: 0.09, fingerDepth: 0.06, tipBeyond: 0.01 },
  fetch: { toolOffset: 0.0, maxOpening: 0.1, fingerDepth: 0.045, tipBeyond: 0.015 },
});
export const FINGER_THICKNESS_M = 0.008; // [m] along the closing axis
export const FINGER_HEIGHT_M = 0.018; // [m] along the end-effector z axis
export const PALM_LENGTH_M = 0.05; // [m] along the approach axis, behind the finger roots
export const CLOSED_GAP_M = 0.01; // [m] gap between closed fingers (nothing held)
export const WRIST_RADIUS_M = 0.012; // [m] rod from the end-effector origin to the palm

/** The edit throttle: at most one mid-drag pose every this many ms; the drag end always sends. */
export const DRAG_SEND_INTERVAL_MS = 200;
/** Instructions page: seconds the animated gripper takes from one step to the next. */
export const DEMO_SECONDS_PER_STEP = 1.2;

/** (r, g, b) 0..255 of step k of n of one arm: the ramp position k / (n - 1) (style.py's rule). */
export function rampRgb(arm, k, n) {
  const [first, last] = RAMP[arm] ?? RAMP.right;
  const t = n > 1 ? k / (n - 1) : 0;
  return first.map((c, i) => Math.round(c + (last[i] - c) * t));
}

export function rgbHex([r, g, b]) {
  return (r << 16) | (g << 8) | b;
}

export function gripperOf(robot) {
  return GRIPPERS[robot] ?? GRIPPERS.pr2;
}
