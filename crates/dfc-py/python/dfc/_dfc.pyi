"""Type stubs of the compiled module ``dfc._dfc`` (re-exported by ``dfc``)."""

import os
from typing import Any, Literal, Optional, Protocol, Sequence, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

class _HasPoints(Protocol):
    """An object whose ``np.asarray(obj.points)`` is (N, 3) floats: an Open3D ``PointCloud``."""

    @property
    def points(self) -> Any: ...

class _HasData(Protocol):
    """An object whose ``np.asarray(obj.data)`` is (D, N) floats: an Open3D ``Feature``."""

    @property
    def data(self) -> Any: ...

_Points = Union[npt.ArrayLike, _HasPoints]
"""Any (N, 3) floating-point array-like (numpy array of any float dtype, list of lists, ...), or
an object with a ``points`` attribute that numpy converts (an Open3D ``PointCloud``)."""
_Features = Union[npt.ArrayLike, _HasData]
"""An (N, D) floating-point array-like with D <= 33, or an object whose ``data`` is (D, N) (an
Open3D ``Feature``, used transposed)."""
_Path = Union[str, os.PathLike[str]]
_Method = Literal["geometric", "sc2", "ransac", "dfc"]
_Preset = Literal["indoor", "outdoor", "object"]

__all__ = [
    "__version__",
    "DfcError",
    "ModelError",
    "OnnxRuntimeError",
    "Config",
    "Registrar",
    "Registration",
    "Multiway",
    "register",
    "register_many",
    "register_correspondences",
    "register_multiway",
    "read_ply",
    "read_cloud",
    "write_ply",
    "voxel_down",
    "estimate_normals",
    "fpfh",
    "match_features",
]

__version__: str

class DfcError(Exception):
    """A dfc failure that is neither bad input (ValueError) nor a file problem (OSError)."""

class ModelError(DfcError):
    """A model that cannot be used: a shipped model not found, or a file that is not the network's ONNX model."""

class OnnxRuntimeError(DfcError):
    """The ONNX Runtime library cannot be found or loaded, or fails during a run."""

@final
class Config:
    """The whole pipeline configuration (sections preprocess, features, matching, model, solver, verify, refine, multiway)."""

    def __new__(
        cls,
        *,
        preset: Optional[_Preset] = None,
        voxel_size_m: Optional[float] = None,
        inlier_threshold_m: Optional[float] = None,
        method: Optional[_Method] = None,
        refine: bool = True,
        seed: int = 0,
    ) -> "Config": ...
    @classmethod
    def from_toml(cls, text: str) -> "Config": ...
    def to_toml(self) -> str: ...
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config": ...
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def seed(self) -> int: ...
    @property
    def method(self) -> Literal["geometric", "sc2", "ransac", "dfc"]: ...
    @property
    def voxel_size_m(self) -> Optional[float]: ...
    @property
    def inlier_threshold_m(self) -> Optional[float]: ...
    @property
    def refine(self) -> bool: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]: ...

@final
class Registration:
    """The result of a registration: ``target_from_source`` and how far to trust it."""

    @property
    def target_from_source(self) -> npt.NDArray[np.float64]: ...
    @property
    def rotation(self) -> npt.NDArray[np.float64]: ...
    @property
    def translation(self) -> npt.NDArray[np.float64]: ...
    @property
    def solver_target_from_source(self) -> npt.NDArray[np.float64]: ...
    @property
    def verified(self) -> bool: ...
    @property
    def reason(self) -> Optional[str]: ...
    @property
    def fitness(self) -> float: ...
    @property
    def rmse_m(self) -> float: ...
    @property
    def num_correspondences(self) -> int: ...
    @property
    def num_inliers(self) -> int: ...
    @property
    def inlier_ratio(self) -> float: ...
    @property
    def voxel_size_m(self) -> float: ...
    @property
    def voxel_auto(self) -> bool: ...
    @property
    def inlier_threshold_m(self) -> float: ...
    @property
    def method(self) -> Literal["geometric", "sc2", "ransac", "dfc"]: ...
    @property
    def num_source_points(self) -> int: ...
    @property
    def num_target_points(self) -> int: ...
    @property
    def icp_iterations(self) -> int: ...
    @property
    def num_hypotheses(self) -> int: ...
    @property
    def runner_up_inliers(self) -> int: ...
    @property
    def wide_search(self) -> bool: ...
    @property
    def origin_m(self) -> tuple[float, float, float]: ...
    @property
    def inlier_mask(self) -> npt.NDArray[np.bool_]: ...
    @property
    def correspondences(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    @property
    def correspondence_indices(self) -> npt.NDArray[np.int64]: ...
    @property
    def timings(self) -> dict[str, float]: ...
    def to_dict(self) -> dict[str, Any]:
        """The registration fields of ``dfc register --json`` (the schema ``RegistrationReport`` of
        dfc-core), as plain JSON-ready values; ``None`` for what was not measured:

        - ``schema_version``: 1.
        - ``target_from_source``: 4 rows of 4 floats, ``p_target = T @ p_source``, metres.
        - ``verified``, ``reason`` (``None`` when verified), ``method``.
        - ``num_correspondences``, ``num_inliers``, ``inlier_ratio``, ``runner_up_inliers``,
          ``num_hypotheses``, ``wide_search`` (whether ``sc2`` searched a second time, wider),
          ``origin_m`` (the working frame's origin, 3 floats: the correspondences are relative to it).
        - ``fitness``, ``rmse_m``, ``overlap_inlier_ratio``, ``voxel_size_m`` (``None`` from
          ``register_correspondences``), ``voxel_auto``, ``inlier_threshold_m``.
        - ``num_source_points``, ``num_target_points`` (after downsampling).
        - ``solver_target_from_source`` (before ICP, 4 rows of 4), ``icp_iterations``.
        - ``timings_ms``: milliseconds per stage, keys ``downsample``, ``normals``, ``features``,
          ``matching``, ``network``, ``model_load``, ``solver``, ``refine``, ``total`` (the CLI
          also writes ``load``).

        The per-correspondence arrays are left out (the pickled state adds them as bytes).
        """
    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> "Registration": ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]: ...

_EdgeStatus = Literal["unverified", "inconsistent", "pruned", "kept"]

class _Edge(TypedDict):
    target: int
    source: int
    verified: bool
    reason: Optional[str]
    num_inliers: int
    fitness: float
    status: _EdgeStatus
    weight: Optional[float]
    target_from_source: npt.NDArray[np.float64]

@final
class Multiway:
    """The result of a multiway registration: ``world_from_fragment`` per fragment, the first fragment's frame the world."""

    @property
    def world_from_fragment(self) -> npt.NDArray[np.float64]: ...
    @property
    def registered(self) -> list[bool]: ...
    @property
    def guessed(self) -> list[bool]: ...
    @property
    def names(self) -> list[str]: ...
    @property
    def edges(self) -> list[_Edge]: ...
    @property
    def voxel_size_m(self) -> float: ...
    @property
    def inlier_threshold_m(self) -> float: ...
    @property
    def graph_iterations(self) -> int: ...
    @property
    def timings_ms(self) -> dict[str, float]: ...
    def to_dict(self) -> dict[str, Any]:
        """The ``data`` of ``dfc multiway --json`` (the schema ``MultiwayReport`` of dfc-core), as
        plain JSON-ready values:

        - ``schema_version``: 1.
        - ``fragments``: per fragment ``name``, ``registered``, ``guessed``,
          ``world_from_fragment`` (4 rows of 4; the CLI also writes ``cloud``).
        - ``edges``: per pair ``target`` and ``source`` (fragment names), ``target_from_source``
          (4 rows of 4), ``verified``, ``reason``, ``num_inliers``, ``fitness``, ``status``,
          ``weight`` (``None`` outside the pose graph).
        - ``pairs``, ``verified``, ``inconsistent``, ``pruned``, ``kept`` (counts of edges),
          ``unregistered`` (names).
        - ``voxel_size_m``, ``inlier_threshold_m``, ``graph_iterations``.
        - ``timings_ms``: ``describe``, ``pairwise``, ``graph``, ``optimize``, ``refine``,
          ``total`` (the CLI also writes ``load``).
        """
    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> "Multiway": ...
    def __eq__(self, value: object, /) -> bool: ...
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]: ...

@final
class Registrar:
    """A configured, reusable registration pipeline; immutable and safe to share between threads."""

    def __new__(cls, config: Optional[Config] = None) -> "Registrar": ...
    @property
    def config(self) -> Config: ...
    def register(self, source: _Points, target: _Points) -> Registration: ...
    def register_correspondences(
        self,
        source_points: _Points,
        target_points: _Points,
        *,
        inlier_threshold_m: Optional[float] = None,
    ) -> Registration: ...
    def register_multiway(
        self, clouds: Sequence[_Points], *, names: Optional[Sequence[str]] = None
    ) -> "Multiway": ...
    def register_many(
        self, pairs: Sequence[tuple[Union[_Points, _Path], Union[_Points, _Path]]], *, threads: Optional[int] = None
    ) -> list[Registration]: ...
    def __reduce__(self) -> tuple[Any, tuple[Config]]: ...

def register(
    source: _Points,
    target: _Points,
    *,
    preset: Optional[_Preset] = None,
    voxel_size_m: Optional[float] = None,
    inlier_threshold_m: Optional[float] = None,
    method: Optional[_Method] = None,
    refine: bool = True,
    seed: int = 0,
    model: Optional[_Path] = None,
    threads: Optional[int] = None,
) -> Registration: ...
def register_correspondences(
    source_points: _Points,
    target_points: _Points,
    *,
    preset: Optional[_Preset] = None,
    inlier_threshold_m: Optional[float] = None,
    method: Optional[_Method] = None,
    seed: int = 0,
    model: Optional[_Path] = None,
) -> Registration: ...
def register_multiway(
    clouds: Sequence[_Points],
    *,
    names: Optional[Sequence[str]] = None,
    preset: Optional[_Preset] = None,
    voxel_size_m: Optional[float] = None,
    method: Optional[_Method] = None,
    refine: bool = True,
    seed: int = 0,
    model: Optional[_Path] = None,
) -> Multiway: ...
def register_many(
    pairs: Sequence[tuple[Union[_Points, _Path], Union[_Points, _Path]]],
    *,
    preset: Optional[_Preset] = None,
    voxel_size_m: Optional[float] = None,
    inlier_threshold_m: Optional[float] = None,
    method: Optional[_Method] = None,
    refine: bool = True,
    seed: int = 0,
    model: Optional[_Path] = None,
    threads: Optional[int] = None,
) -> list[Registration]: ...
def read_ply(path: _Path) -> npt.NDArray[np.float32] | npt.NDArray[np.float64]: ...
def read_cloud(path: _Path) -> npt.NDArray[np.float32] | npt.NDArray[np.float64]: ...
def write_ply(path: _Path, points: _Points, *, normals: Optional[_Points] = None) -> None: ...
def voxel_down(points: _Points, voxel_size_m: float) -> npt.NDArray[np.float32]: ...
def estimate_normals(
    points: _Points,
    *,
    radius_m: float,
    max_neighbors: int = 30,
    orientation: Union[Literal["towards_centroid", "none"], Sequence[float], None] = None,
) -> npt.NDArray[np.float32]: ...
def fpfh(
    points: _Points,
    *,
    radius_m: float,
    max_neighbors: int = 100,
    normals: Optional[_Points] = None,
    normal_radius_m: Optional[float] = None,
    normal_max_neighbors: int = 30,
) -> npt.NDArray[np.float32]: ...
def match_features(
    source_features: _Features,
    target_features: _Features,
    *,
    mutual: bool = False,
    max_correspondences: int = 5000,
    seed: int = 0,
) -> npt.NDArray[np.int64]: ...

def _after_fork_in_child() -> None:
    """Internal: called in a child just forked (``os.register_at_fork``); the next call builds new thread pools."""
