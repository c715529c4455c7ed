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
_RefineMethod = Literal["point_to_plane", "point_to_point", "gicp", "point-to-plane", "point-to-point"]
_Transform = npt.ArrayLike
"""A 4x4 rigid transform ``target_from_source`` (``p_target = T @ p_source``, metres): any array-like
of numbers, read as float64; its rotation orthonormal within 1e-3 and its last row ``0 0 0 1``."""

__all__ = [
    "__version__",
    "DfcError",
    "ModelError",
    "OnnxRuntimeError",
    "Config",
    "Registrar",
    "Registration",
    "Multiway",
    "Refinement",
    "Evaluation",
    "register",
    "register_many",
    "register_correspondences",
    "register_multiway",
    "refine",
    "evaluate",
    "render",
    "read_ply",
    "read_cloud",
    "write_ply",
    "write_cloud",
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
    ) -> "Config":
        """A configuration from a preset ('indoor', 'outdoor', 'object'; None: the defaults, the
        voxel chosen from the clouds) and the same keyword options as ``dfc.register``. Raises
        ValueError for an unknown preset or an out-of-range value."""
    @classmethod
    def from_toml(cls, text: str) -> "Config":
        """Parses a TOML document (as ``dfc config`` prints); missing fields take their defaults,
        unknown fields raise ValueError."""
    def to_toml(self) -> str:
        """The configuration as TOML (fields that are None are left out: they take their default)."""
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config":
        """A configuration from a (possibly partial) nested dict, as ``to_dict`` returns; missing
        fields take their defaults, unknown fields raise ValueError."""
    def to_dict(self) -> dict[str, Any]:
        """The configuration as a nested dict of plain values, one key per section (``preprocess``,
        ``features``, ``matching``, ``model``, ``solver``, ``verify``, ``refine``, ``multiway``)."""
    @property
    def seed(self) -> int:
        """Seed of every random choice."""
    @property
    def method(self) -> Literal["geometric", "sc2", "ransac", "dfc"]:
        """The solver: 'sc2' (the default), 'geometric', 'ransac' or 'dfc'."""
    @property
    def voxel_size_m(self) -> Optional[float]:
        """The voxel size, metres (None: chosen from the clouds)."""
    @property
    def inlier_threshold_m(self) -> Optional[float]:
        """The inlier threshold tau, metres (None: 2 voxels)."""
    @property
    def refine(self) -> bool:
        """Whether ICP refinement runs."""
    def __eq__(self, value: object, /) -> bool:
        """The same settings, field by field."""
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles the configuration as its ``to_dict()``."""

@final
class Registration:
    """The result of a registration: ``target_from_source`` and how far to trust it."""

    @property
    def target_from_source(self) -> npt.NDArray[np.float64]:
        """The 4x4 float64 matrix T with ``p_target = T @ p_source`` (metres)."""
    @property
    def rotation(self) -> npt.NDArray[np.float64]:
        """The 3x3 rotation of ``target_from_source``."""
    @property
    def translation(self) -> npt.NDArray[np.float64]:
        """The translation of ``target_from_source``, metres, shape (3,)."""
    @property
    def solver_target_from_source(self) -> npt.NDArray[np.float64]:
        """The solver's transform before ICP, 4x4 float64."""
    @property
    def verified(self) -> bool:
        """Whether the transform passed verification: enough inliers, an unambiguous winner,
        non-degenerate geometry."""
    @property
    def reason(self) -> Optional[str]:
        """Why it did not pass verification; None when verified."""
    @property
    def fitness(self) -> float:
        """Fraction of the downsampled source points within the inlier threshold of the target after
        alignment (NaN for ``register_correspondences``, which has no clouds)."""
    @property
    def rmse_m(self) -> float:
        """RMS distance of those points to the target, metres (NaN for
        ``register_correspondences``)."""
    @property
    def num_correspondences(self) -> int:
        """Putative correspondences the solver saw."""
    @property
    def num_inliers(self) -> int:
        """Correspondences within the inlier threshold under the solver's transform."""
    @property
    def inlier_ratio(self) -> float:
        """``num_inliers / num_correspondences``."""
    @property
    def voxel_size_m(self) -> float:
        """The voxel size used, metres (NaN for ``register_correspondences``)."""
    @property
    def voxel_auto(self) -> bool:
        """Whether the voxel size was chosen from the clouds."""
    @property
    def inlier_threshold_m(self) -> float:
        """The inlier threshold tau used, metres."""
    @property
    def method(self) -> Literal["geometric", "sc2", "ransac", "dfc"]:
        """The solver that ran: 'sc2', 'geometric', 'ransac' or 'dfc'."""
    @property
    def num_source_points(self) -> int:
        """Source points after downsampling (without clouds: the correspondences)."""
    @property
    def num_target_points(self) -> int:
        """Target points after downsampling (without clouds: the correspondences)."""
    @property
    def icp_iterations(self) -> int:
        """ICP iterations run (0 when refinement is off)."""
    @property
    def num_hypotheses(self) -> int:
        """Hypotheses the solver scored."""
    @property
    def runner_up_inliers(self) -> int:
        """The most correspondences another hypothesis explains outside the winner's inliers (0 for
        RANSAC)."""
    @property
    def wide_search(self) -> bool:
        """Whether method 'sc2' searched a second time, wider, because its first answer was not
        clearly trusted (the answer is the wide search's)."""
    @property
    def origin_m(self) -> tuple[float, float, float]:
        """The working frame's origin (x, y, z), metres: ``correspondences`` are relative to it.
        Zero unless the clouds lie farther than 1 km from zero; ``target_from_source`` is always
        in the clouds' own coordinates."""
    @property
    def inlier_mask(self) -> npt.NDArray[np.bool_]:
        """Per correspondence: whether it is an inlier under the solver's transform, bool (M,)."""
    @property
    def correspondences(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
        """The correspondences the solver saw: (source points (M, 3), target points (M, 3)),
        float32, relative to ``origin_m``."""
    @property
    def correspondence_indices(self) -> npt.NDArray[np.int64]:
        """Indices of the correspondences in the downsampled source and target clouds, int64 (M, 2)."""
    @property
    def timings(self) -> dict[str, float]:
        """Wall time of each stage, milliseconds: downsample_ms, normals_ms, features_ms,
        matching_ms, network_ms and model_load_ms (method 'dfc'; 0 otherwise), solver_ms,
        refine_ms, total_ms."""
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
    def _from_state(cls, state: dict[str, Any]) -> "Registration":
        """Rebuilds a Registration from its pickled state."""
    def __eq__(self, value: object, /) -> bool:
        """Equal results: the same report (timings aside; NaN fields compare equal), inlier mask and
        correspondences."""
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles the whole result, the per-correspondence arrays included."""

@final
class Refinement:
    """The result of ``dfc.refine``: the refined ``target_from_source``, whether it converged, and
    the refined pose measured as ``dfc.evaluate`` measures it. A value whether or not it converged;
    picklable."""

    @property
    def target_from_source(self) -> npt.NDArray[np.float64]:
        """The refined 4x4 float64 matrix T with ``p_target = T @ p_source`` (metres)."""
    @property
    def init_target_from_source(self) -> npt.NDArray[np.float64]:
        """The pose it started from (``init``), 4x4 float64."""
    @property
    def method(self) -> Literal["point_to_point", "point_to_plane", "gicp"]:
        """The metric: 'point_to_point', 'point_to_plane' or 'gicp'."""
    @property
    def converged(self) -> bool:
        """Whether it settled within ``max_iterations`` (an update below the tolerances, or a
        return to one of the last four poses). False also when fewer than six points could be
        paired."""
    @property
    def iterations(self) -> int:
        """Iterations run."""
    @property
    def fitness(self) -> float:
        """Fraction of the source points with a target point closer than ``threshold_m`` under the
        refined pose."""
    @property
    def inlier_rmse_m(self) -> float:
        """RMS distance of those pairs, metres (0 without pairs)."""
    @property
    def num_correspondences(self) -> int:
        """Source points paired under the refined pose."""
    @property
    def threshold_m(self) -> float:
        """The pairing (and evaluation) threshold used, metres."""
    @property
    def threshold_auto(self) -> bool:
        """Whether the threshold was chosen from the clouds."""
    @property
    def voxel_size_m(self) -> Optional[float]:
        """The voxel the clouds were downsampled with, metres (None: as given)."""
    @property
    def num_source_points(self) -> int:
        """Source points refined on (after downsampling)."""
    @property
    def num_target_points(self) -> int:
        """Target points refined on (after downsampling)."""
    @property
    def origin_m(self) -> tuple[float, float, float]:
        """The working frame's origin (x, y, z), metres: zero unless the clouds lie far from zero;
        ``target_from_source`` is always in the clouds' own coordinates."""
    @property
    def information_matrix(self) -> npt.NDArray[np.float64]:
        """The 6x6 information matrix of the refined pose (twists [omega; v]), float64."""
    @property
    def timings(self) -> dict[str, float]:
        """Wall time of each stage, milliseconds: downsample_ms, normals_ms, refine_ms,
        evaluate_ms, total_ms."""
    @property
    def evaluation(self) -> "Evaluation":
        """The refined pose's measurement, as ``dfc.evaluate`` gives it (on the clouds refined on)."""
    def to_dict(self) -> dict[str, Any]:
        """The fields of ``dfc refine --json`` (the schema ``RefineReport`` of dfc-core), as plain
        JSON-ready values:

        - ``schema_version``: 1.
        - ``target_from_source``, ``init_target_from_source``: 4 rows of 4 floats, metres.
        - ``method``, ``converged``, ``iterations``.
        - ``fitness``, ``inlier_rmse_m``, ``num_correspondences``: the refined pose evaluated at
          ``threshold_m``; ``threshold_auto``; ``voxel_size_m`` (``None``: as given).
        - ``num_source_points``, ``num_target_points`` (after downsampling), ``origin_m``.
        - ``information_matrix``: 6 rows of 6 floats.
        - ``timings_ms``: milliseconds per stage, keys ``downsample``, ``normals``, ``refine``,
          ``evaluate``, ``total`` (the CLI also writes ``load``).
        """
    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> "Refinement":
        """Rebuilds a Refinement from its pickled state (``to_dict()``)."""
    def __eq__(self, value: object, /) -> bool:
        """Equal results: the same fields, timings aside."""
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles the result as ``to_dict()``."""

@final
class Evaluation:
    """The result of ``dfc.evaluate``: how well a pose aligns two clouds, with Open3D's definitions
    (``evaluate_registration``, ``get_information_matrix_from_point_clouds``). Picklable."""

    @property
    def target_from_source(self) -> npt.NDArray[np.float64]:
        """The pose measured, 4x4 float64, ``p_target = T @ p_source`` (metres)."""
    @property
    def threshold_m(self) -> float:
        """Pairs are closer than this, metres."""
    @property
    def fitness(self) -> float:
        """``num_correspondences / num_source_points``."""
    @property
    def inlier_rmse_m(self) -> float:
        """RMS distance of the pairs, metres (0 without pairs)."""
    @property
    def num_correspondences(self) -> int:
        """Source points whose nearest target point lies closer than ``threshold_m`` once moved."""
    @property
    def num_source_points(self) -> int:
        """Points of the source."""
    @property
    def num_target_points(self) -> int:
        """Points of the target."""
    @property
    def information_matrix(self) -> npt.NDArray[np.float64]:
        """The 6x6 information matrix, float64: the sum of G^T G over the pairs' target points q,
        G = [-[q]x | I] (twists [omega; v]), about the clouds' origin, as Open3D's."""
    def to_dict(self) -> dict[str, Any]:
        """The fields of ``dfc evaluate --json`` (the schema ``EvaluationReport`` of dfc-core), as
        plain JSON-ready values: ``schema_version``, ``target_from_source`` (4 rows of 4),
        ``threshold_m``, ``fitness``, ``inlier_rmse_m``, ``num_correspondences``,
        ``num_source_points``, ``num_target_points``, ``information_matrix`` (6 rows of 6)."""
    @classmethod
    def _from_state(cls, state: dict[str, Any]) -> "Evaluation":
        """Rebuilds an Evaluation from its pickled state (``to_dict()``)."""
    def __eq__(self, value: object, /) -> bool:
        """Equal evaluations: the same fields."""
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles the result as ``to_dict()``."""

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
    def world_from_fragment(self) -> npt.NDArray[np.float64]:
        """Per fragment, the 4x4 transform with ``p_world = T @ p_fragment`` (metres): float64,
        shape (K, 4, 4). The first fragment's is the identity; an unregistered one's is a guess
        (see ``guessed``) or the identity."""
    @property
    def registered(self) -> list[bool]:
        """Per fragment: whether trusted pairs connect it to the first fragment."""
    @property
    def guessed(self) -> list[bool]:
        """Per fragment not registered: whether its pose is a guess, chained from the best-supported
        untrusted pair to a placed fragment (better than nothing for a map; not to be trusted)."""
    @property
    def names(self) -> list[str]:
        """The fragments' labels (``names``, or 'fragment 0', 'fragment 1', ...)."""
    @property
    def edges(self) -> list[_Edge]:
        """Every pair tried, as dicts: target and source (fragment indices, target < source),
        verified, reason, num_inliers, fitness (of the pairwise registration), status
        ('unverified', 'inconsistent', 'pruned' or 'kept'), weight (the final line-process
        weight, None outside the pose graph), target_from_source (the pairwise 4x4 float64)."""
    @property
    def voxel_size_m(self) -> float:
        """The voxel size used for every fragment, metres."""
    @property
    def inlier_threshold_m(self) -> float:
        """The inlier threshold tau, metres."""
    @property
    def graph_iterations(self) -> int:
        """Levenberg-Marquardt iterations of the pose-graph optimisations, all together."""
    @property
    def timings_ms(self) -> dict[str, float]:
        """Wall time of each stage, milliseconds: describe, pairwise, graph, optimize, refine,
        total."""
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
    def _from_state(cls, state: dict[str, Any]) -> "Multiway":
        """Rebuilds a Multiway from its pickled state."""
    def __eq__(self, value: object, /) -> bool:
        """Equal results: the same report, timings aside."""
    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles the whole result."""

@final
class Registrar:
    """A configured, reusable registration pipeline; immutable and safe to share between threads."""

    def __new__(cls, config: Optional[Config] = None) -> "Registrar":
        """A registrar for ``config`` (None: ``dfc.Config()``, the defaults). With method 'dfc', the
        ONNX Runtime library is found here (the ``onnxruntime`` package: ``pip install
        'dfc-registration[learned]'``)."""
    @property
    def config(self) -> Config:
        """The configuration."""
    def register(self, source: _Points, target: _Points) -> Registration:
        """Registers ``source`` onto ``target`` ((N, 3) float arrays, or Open3D ``PointCloud``
        objects); the GIL is released meanwhile."""
    def register_correspondences(
        self,
        source_points: _Points,
        target_points: _Points,
        *,
        inlier_threshold_m: Optional[float] = None,
    ) -> Registration:
        """Runs the solver and verification on given correspondences: row i of ``source_points``
        matches row i of ``target_points``. ``inlier_threshold_m`` defaults to the config's."""
    def register_multiway(
        self, clouds: Sequence[_Points], *, names: Optional[Sequence[str]] = None
    ) -> "Multiway":
        """Registers the fragments ``clouds`` (two or more (N, 3) float arrays) into the frame of
        the first (the config's ``multiway`` section for the stages after the pairs); ``names``
        label them. The GIL is released meanwhile."""
    def register_many(
        self, pairs: Sequence[tuple[Union[_Points, _Path], Union[_Points, _Path]]], *, threads: Optional[int] = None
    ) -> list[Registration]:
        """Registers every (source, target) pair (arrays or paths), each cloud described once,
        pairs in parallel; results in the order of ``pairs``. The GIL is released meanwhile."""
    def __reduce__(self) -> tuple[Any, tuple[Config]]:
        """Pickles the registrar as its configuration."""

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
) -> Registration:
    """Registers ``source`` onto ``target`` ((N, 3) float arrays, or Open3D ``PointCloud`` objects):
    returns a Registration with ``target_from_source``, whether it is verified, and diagnostics.
    The GIL is released meanwhile.

    ``preset``: 'indoor', 'outdoor', 'object' or None (the voxel is chosen from the clouds); the
    other options override it. ``voxel_size_m``: the downsampling voxel, metres.
    ``inlier_threshold_m``: the distance, in metres, under which a correspondence counts as an
    inlier (default: the preset's, else 2 x the voxel size). ``method``: 'sc2' (the default),
    'geometric', 'ransac' or 'dfc' (the trained network, through the ``onnxruntime`` package's
    library: ``pip install 'dfc-registration[learned]'``). ``refine``: whether ICP runs.
    ``seed``: seed of every random choice. ``model``: an ONNX model for method 'dfc' (default: the
    shipped indoor or outdoor model, chosen by the inlier threshold); giving one implies method
    'dfc'. ``threads``: how many worker threads the call uses (and ONNX Runtime's intra-op threads
    for method 'dfc'; default: one per core, or ``RAYON_NUM_THREADS``); the result does not depend
    on it.

    Raises ValueError for bad arrays or options, ``dfc.ModelError`` / ``dfc.OnnxRuntimeError``
    when method 'dfc' cannot run.
    """
def register_correspondences(
    source_points: _Points,
    target_points: _Points,
    *,
    preset: Optional[_Preset] = None,
    inlier_threshold_m: Optional[float] = None,
    method: Optional[_Method] = None,
    seed: int = 0,
    model: Optional[_Path] = None,
) -> Registration:
    """Registers your own correspondences (from FCGF or any learned descriptor): row i of
    ``source_points`` matches row i of ``target_points``, most matches may be wrong. Runs the
    solver and verification (no ICP: there are no clouds). ``inlier_threshold_m`` defaults to the
    preset's; the other options are those of ``register``."""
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
) -> Multiway:
    """Registers the fragments ``clouds`` (a sequence of two or more (N, 3) float arrays, scans of
    one scene) into the frame of the first: returns a Multiway with ``world_from_fragment`` per
    fragment, which fragments registered, and what became of every pair. Every pair is
    registered; the pairs that verify and agree around triangles become the edges of a robust
    pose graph. ``names`` label the fragments (in errors and ``to_dict()``); the other options
    are those of ``register``. The GIL is released meanwhile."""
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
) -> list[Registration]:
    """Registers every (source, target) pair of ``pairs`` (arrays or paths; the same array object
    or file counts as one cloud, described once), pairs in parallel; results in the order of
    ``pairs``. The options are those of ``register``. The GIL is released meanwhile."""
def refine(
    source: Union[_Points, _Path],
    target: Union[_Points, _Path],
    init: _Transform,
    *,
    method: _RefineMethod = "point_to_plane",
    threshold_m: Optional[float] = None,
    max_iterations: int = 30,
    voxel_size_m: Optional[float] = None,
    num_neighbors: int = 20,
    tolerance_rad: float = 1e-6,
    tolerance_m: float = 1e-6,
    gicp_epsilon: float = 1e-3,
    threads: Optional[int] = None,
) -> Refinement:
    """Refines ``init`` (a 4x4 ``target_from_source`` you have: from ``dfc.register``, odometry, a
    guess) by ICP on ``source`` and ``target`` ((N, 3) float arrays, Open3D ``PointCloud`` objects,
    or paths of cloud files): returns a Refinement, whether or not it converged. What Open3D's
    ``registration_icp`` / ``registration_generalized_icp`` and small_gicp's ``align`` do. The GIL
    is released meanwhile.

    ``method``: 'point_to_plane' (the default), 'point_to_point' or 'gicp' (generalized ICP,
    plane-to-plane); '-' may stand for '_'. ``threshold_m``: points farther apart are not
    paired, metres, also the threshold of the reported fitness (default: 2 x ``voxel_size_m`` if
    given, else 2 x the voxel ``dfc.register`` would choose). ``max_iterations``: at most this
    many (1 to 10000). ``voxel_size_m``: downsample both clouds first (default: as given).
    ``num_neighbors``: neighbours of each point for normals and covariances (3 to 10000).
    ``tolerance_rad``, ``tolerance_m``: converged when an update rotates and translates by less.
    ``gicp_epsilon``: the plane covariances' smallest eigenvalue (generalized ICP).
    ``threads``: worker threads (default: one per core); the result does not depend on it.

    Raises ValueError for bad arrays, a transform that is not rigid, or options out of range;
    OSError for a file that cannot be read.
    """
def evaluate(
    source: Union[_Points, _Path],
    target: Union[_Points, _Path],
    transform: _Transform,
    threshold_m: float,
    *,
    threads: Optional[int] = None,
) -> Evaluation:
    """Measures how well ``transform`` (a 4x4 ``target_from_source``) aligns ``source`` with
    ``target`` ((N, 3) float arrays or paths): each moved source point is paired with its nearest
    target point if closer than ``threshold_m`` metres. Returns an Evaluation with ``fitness``,
    ``inlier_rmse_m``, ``num_correspondences`` and the 6x6 ``information_matrix``, with Open3D's
    definitions (``evaluate_registration``, ``get_information_matrix_from_point_clouds``). The GIL
    is released meanwhile. Raises ValueError for bad arrays, a transform that is not rigid or a
    threshold that is not positive; OSError for a file that cannot be read."""
def render(
    source: Union[_Points, _Path],
    target: Union[_Points, _Path],
    transform: Union[_Transform, Registration, Refinement, None] = None,
    path: Optional[_Path] = None,
    *,
    lines: Optional[tuple[_Points, _Points]] = None,
    title: Optional[str] = None,
    panel_px: int = 400,
    point_radius_px: int = 1,
    max_lines: int = 200,
    threads: Optional[int] = None,
) -> Optional[bytes]:
    """Draws ``source`` and ``target`` ((N, 3) float arrays or paths of cloud files) before and
    after alignment: the picture of ``dfc register --render``, six panels (upper row before,
    lower row after; views top, front, side), the source amber, the target blue, correspondences
    as green lines in the upper row. Returns the PNG's bytes, or writes it to ``path`` (a name
    ending in .png) and returns None. The GIL is released meanwhile.

    ``transform``: the ``target_from_source`` to draw: a 4x4 array-like, a Registration (its pose,
    its inlier correspondences as the lines, and a title saying what it is), a Refinement (its
    pose), or None (the identity: both rows show the clouds as given). ``lines``:
    correspondences to draw instead, a ``(source_points, target_points)`` pair of (M, 3) arrays
    in the clouds' own coordinates. ``title``: the text line above the legend (default: the
    files' names when given as paths, and a Registration's method, verification and inliers).
    ``panel_px``: each panel's side (64 to 4096; 400 makes a 1256 x 936 picture).
    ``point_radius_px``: a point's square splat radius (0 to 16). ``max_lines``: the most lines
    drawn (an even subsample of more).

    Raises ValueError for bad arrays or options; OSError for a path not ending in .png, a file
    that cannot be read or written.
    """
def read_ply(path: _Path) -> npt.NDArray[np.float32] | npt.NDArray[np.float64]:
    """Reads a PLY file (ascii or binary; float or double x/y/z) as an (N, 3) float32 array (float64
    for coordinates farther than 1 km from zero, which float32 would round). Raises OSError for a
    file that cannot be read or is not a valid point cloud."""
def read_cloud(path: _Path) -> npt.NDArray[np.float32] | npt.NDArray[np.float64]:
    """Reads a point cloud (PLY, PCD, XYZ/TXT, NPY, KITTI .bin or LAS/LAZ, chosen by the extension) as an (N, 3) float32
    array (float64 for coordinates farther than 1 km from zero, which float32 would round).
    Raises OSError for a file that cannot be read or is not a valid point cloud."""
def write_ply(path: _Path, points: _Points, *, normals: Optional[_Points] = None) -> None:
    """Writes ``points`` ((N, 3) floats; optionally ``normals`` of the same shape) as a binary PLY
    file (doubles for coordinates farther than 1 km from zero). Raises OSError if the file cannot
    be written."""
def write_cloud(
    path: _Path,
    points: _Points,
    *,
    normals: Optional[_Points] = None,
    colors: Optional[npt.ArrayLike] = None,
) -> None:
    """Writes ``points`` ((N, 3) floats) as a PLY or PCD file, chosen by the extension (.ply,
    .pcd), with optional ``normals`` ((N, 3) floats) and ``colors`` ((N, 3): integers 0-255, or
    floats 0-1 as Open3D keeps them). Float64 coordinates far from zero are written as doubles.
    Raises ValueError for bad arrays and OSError for another extension or a file that cannot be
    written."""
def voxel_down(points: _Points, voxel_size_m: float) -> npt.NDArray[np.float32]:
    """Downsamples ``points`` ((N, 3) floats) to one point (the centroid) per occupied voxel of edge
    ``voxel_size_m`` metres; returns (M, 3) float32, sorted by voxel."""
def estimate_normals(
    points: _Points,
    *,
    radius_m: float,
    max_neighbors: int = 30,
    orientation: Union[Literal["towards_centroid", "none"], Sequence[float], None] = None,
) -> npt.NDArray[np.float32]:
    """Unit normals ((N, 3) float32) by PCA over each point's ``max_neighbors`` nearest neighbours
    within ``radius_m`` metres. ``orientation``: 'towards_centroid' (the default: invariant under
    rigid motion), 'none' (the sign PCA gives), or a viewpoint (x, y, z) to face."""
def fpfh(
    points: _Points,
    *,
    radius_m: float,
    max_neighbors: int = 100,
    normals: Optional[_Points] = None,
    normal_radius_m: Optional[float] = None,
    normal_max_neighbors: int = 30,
) -> npt.NDArray[np.float32]:
    """33-bin FPFH descriptors ((N, 33) float32, Open3D's definition) of ``points`` with neighbours
    within ``radius_m`` metres (at most ``max_neighbors``). Without ``normals``, they are
    estimated first with ``normal_radius_m`` (default: 0.4 x ``radius_m``) and
    ``normal_max_neighbors``, oriented towards the centroid."""
def match_features(
    source_features: _Features,
    target_features: _Features,
    *,
    mutual: bool = False,
    max_correspondences: int = 5000,
    seed: int = 0,
) -> npt.NDArray[np.int64]:
    """Matches each source descriptor to its nearest target descriptor (Euclidean; (N, D) float
    arrays with D <= 33, e.g. FPFH or a 32-d learned descriptor; an Open3D ``Feature``, whose
    ``data`` is (33, N), is read transposed). ``mutual`` keeps only pairs that are each other's
    nearest neighbour; at most ``max_correspondences`` pairs are kept (a seeded uniform
    subsample). Returns (M, 2) int64: rows (source index, target index)."""

def _after_fork_in_child() -> None:
    """Internal: called in a child just forked (``os.register_at_fork``); the next call builds new thread pools."""
