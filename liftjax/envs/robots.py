"""The FetchReach robots: name -> (MJCF file beside the env, welded body, rough initial joint
angles that the weld then settles, or None)."""

import numpy as np

ROBOTS = {
    "gripper": ("reach_gripper.xml", "gripper", None),
    "arm": ("reach_arm.xml", "gripper_link", np.array([0, 0, -0.829, 0, 1.443, 0, 0.957, 0])),
}
