"""vimu: fuse several MEMS IMUs on one rigid body into a virtual IMU and evaluate it in VIO.

Subpackages: ``vimu.fusion`` (virtual IMU, noise, simulation; pure numpy/scipy),
``vimu.datasets`` (every reader and writer), ``vimu.vio`` (GTSAM back end) and
``vimu.eval`` (alignment, metrics, reports). The ``vimu`` command sits on top.
"""

from vimu.core.errors import VimuError
from vimu.core.version import __version__

__all__ = ["VimuError", "__version__"]
