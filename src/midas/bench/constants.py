"""The simulator's own numbers, restated from VIMA-Bench (spec/vima-bench.md §0, §5, §6). What other packages
must agree on (action bounds, views, image shape, tasks, seeds) is in midas.contract.

Kept in one place because a compatible clone lives or dies by these values matching the original."""

from __future__ import annotations

import numpy as np

from midas.contract import ACTION_HIGH, ACTION_LOW, IMAGE_SHAPE

# Workspace (metres). The "left the workspace" failure test uses the same 2-D box.
WORKSPACE_LOW = np.array([*ACTION_LOW, 0.0])  # the action box (midas.contract) with its height range
WORKSPACE_HIGH = np.array([*ACTION_HIGH, 0.3])
WORKSPACE_CENTER = (0.5, 0.0)

# Heightmap used by the pose sampler and the oracles: 0.003125 m pixels give 160 x 320.
PIXEL_SIZE = 0.003125
HEIGHTMAP_SHAPE = (160, 320)

# Physics.
SIM_HZ = 240
GRAVITY = -9.8
SETTLE_SPEED = 5e-3  # m/s: a scene is static once every object is slower than this
SETTLE_MAX_STEPS = 1000  # simulated steps, never wall-clock

# Observations.
IMAGE_HEIGHT, IMAGE_WIDTH = IMAGE_SHAPE

# Segmentation ids (VIMA convention): plane 0, workspace 1, task objects after.
PLANE_ID = 0
WORKSPACE_ID = 1

# End effectors, as encoded in obs["ee"].
SUCTION = 0
SPATULA = 1
END_EFFECTORS = {"suction": SUCTION, "spatula": SPATULA}

# Success tolerances.
DEFAULT_POS_EPS = 0.01
ROT_EPS = np.deg2rad(15.0)

# Neutral grey used by the novel-concept tasks for prompt images (RGB 186/176/172).
NEUTRAL_GREY = (186 / 255, 176 / 255, 172 / 255)
