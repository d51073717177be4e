"""Physical constants shared by every layer (CONVENTIONS: SI units, world Z up)."""

from __future__ import annotations

import numpy as np

#: Magnitude of gravity [m/s²] used throughout, as GTSAM's ``PreintegrationParams.MakeSharedU(9.81)``.
GRAVITY = 9.81

#: Gravity in the world frame (Z up) [m/s²], shape (3,). At rest an accelerometer reads −g = +9.81 up.
GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY])
GRAVITY_WORLD.setflags(write=False)

#: Standard gravity [m/s²], only for converting datasheet values given in g.
STANDARD_GRAVITY = 9.80665
