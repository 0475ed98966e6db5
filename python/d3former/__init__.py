"""Point-cloud registration with D3Former (learned) or FPFH + RANSAC, on numpy arrays.

>>> import numpy as np, d3former
>>> reg = d3former.register(np.load("source.npy"), np.load("target.npy"), method="fpfh")
>>> reg.T_target_source  # 4x4 float64, maps source points into the target frame

The same code as the ``d3former`` command line, so the same input gives the same bits as
``d3former register --json``. Errors: ``ValueError`` for bad arrays or options,
``OSError`` for unreadable files, ``d3former.RegistrationError`` when no transform was found.
"""

from ._d3former import Registrar, Registration, RegistrationError, __version__, read_cloud, register

__all__ = ["Registrar", "Registration", "RegistrationError", "read_cloud", "register", "__version__"]
