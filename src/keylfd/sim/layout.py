"""Fixed geometry of the simulated workplace (metres, robot frame = world frame).

The arm's base is the origin of the robot frame, mounted on a pedestal beside the
table; the table top is the plane z = TABLE_TOP_Z and extends in front of the
arm (+x).  Scenes place their objects on the table around OBJECT_CENTRE; the
overhead camera looks straight down at CAMERA_TARGET from about 1.2 m above the
table, as the paper's overhead Xtion.
"""

from __future__ import annotations

import numpy as np

#: Height of the table's top surface in the robot frame.
TABLE_TOP_Z = 0.0
#: Table top centre (x, y) and half-sizes (x, y); the top is 4 cm thick.
TABLE_CENTRE_XY = np.array([0.60, 0.0])
TABLE_HALF_XY = np.array([0.40, 0.55])
TABLE_THICKNESS = 0.04
#: Where scenes put the object of attention (before their per-pose offsets).
OBJECT_CENTRE_XY = np.array([0.55, 0.0])
#: Overhead camera: position in the robot frame and the point it looks at.
CAMERA_POSITION = np.array([0.55, 0.0, TABLE_TOP_Z + 1.2])
CAMERA_TARGET = np.array([0.55, 0.0, TABLE_TOP_Z])
#: Image size and horizontal / vertical field of view of an ASUS Xtion Pro Live.
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480
FOV_DEG = (58.0, 45.0)
