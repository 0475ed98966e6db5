"""Type stubs of the d3former Python package (the native module ``d3former._d3former``)."""

from os import PathLike
from typing import Dict, Literal, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

Method = Literal["fpfh", "learned"]
Estimator = Literal["svd", "lgr", "ransac"]
Scene = Literal["indoor", "outdoor"]
Cloud = npt.ArrayLike  # (N, 3) float32 or float64

class RegistrationError(RuntimeError):
    """The inputs were valid but no transform was found (the CLI's exit code 1)."""

class Registration:
    """The result of one registration."""

    @property
    def T_target_source(self) -> npt.NDArray[np.float64]:
        """4x4 rigid transform that maps source points into the target frame (metres)."""
    @property
    def inliers(self) -> int:
        """Correspondences within the estimator's inlier threshold under the estimate."""
    @property
    def fitness(self) -> float:
        """Open3D's fitness: fraction of source points within fitness_threshold_m of the target."""
    @property
    def inlier_rmse_m(self) -> float:
        """Open3D's inlier_rmse (metres) over those source points (0 when there are none)."""
    @property
    def fitness_threshold_m(self) -> float:
        """The distance threshold of fitness (0.05 m indoor, 0.3 m outdoor)."""
    @property
    def correspondence_inlier_rmse_m(self) -> float:
        """RMSE (metres) of the estimator's inlier correspondences."""
    @property
    def num_correspondences(self) -> int:
        """Correspondences handed to the estimator."""
    @property
    def method(self) -> str: ...
    @property
    def estimator(self) -> str: ...
    @property
    def scene(self) -> str:
        """"indoor" or "outdoor" (given, or detected from the clouds' extent)."""
    @property
    def timings_ms(self) -> Dict[str, float]:
        """Wall time per stage (describe/backbone per cloud, match, pose) and total, in ms."""

def register(
    source: Cloud,
    target: Cloud,
    method: Method = "fpfh",
    estimator: Estimator = "ransac",
    voxel_size: Optional[float] = None,
    samples: Optional[int] = None,
    model: Optional[Union[str, PathLike[str]]] = None,
    seed: int = 0,
    *,
    preset: Optional[str] = None,
    scene: Optional[Scene] = None,
    ransac_iters: int = 50000,
) -> Registration:
    """Registers ``source`` onto ``target`` (both ``(N, 3)`` float32/float64, metres).

    Same options and same results as ``d3former register``: ``voxel_size`` (FPFH, default
    0.05 indoors / 0.3 outdoors), ``samples`` (learned: RKDL's sampling plan, default 5000;
    FPFH: a seeded random subset of the correspondences), ``model`` (learned: a
    ``.safetensors`` file; default the embedded model), ``seed`` (RANSAC and subsets).
    The GIL is released while it computes.

    Raises ``ValueError`` (bad arrays: wrong shape, NaN/inf, empty; bad options),
    ``OSError`` (an unreadable model file), ``RegistrationError`` (no transform found).
    """

class Registrar:
    """Options (and the learned model) loaded once, then many pairs registered with them."""

    def __init__(
        self,
        method: Method = "fpfh",
        estimator: Estimator = "ransac",
        voxel_size: Optional[float] = None,
        samples: Optional[int] = None,
        model: Optional[Union[str, PathLike[str]]] = None,
        seed: int = 0,
        *,
        preset: Optional[str] = None,
        scene: Optional[Scene] = None,
        ransac_iters: int = 50000,
    ) -> None: ...
    def register(self, source: Cloud, target: Cloud) -> Registration:
        """Registers one pair (GIL released while computing)."""
    @property
    def method(self) -> str: ...
    @property
    def estimator(self) -> str: ...

def read_cloud(path: Union[str, PathLike[str]]) -> npt.NDArray[np.float32]:
    """Reads a .ply / .pcd / .bin (KITTI) / .npy scan as an ``(N, 3)`` float32 array."""
