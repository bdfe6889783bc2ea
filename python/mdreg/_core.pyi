"""Native core of mdreg (pybind11): PCD I/O, the C++ catalogue reader and the evaluator.

Arrays: ``xyz`` (H, W, 3) float32 metres, NaN where invalid; ``rgb`` (H, W, 3) uint8 R, G, B;
matrices float64. Errors raise ``mdreg.Error`` (a RuntimeError) with the C++ message.
The evaluator part (EvalOptions ... evaluate_sample) exists when ``has_eval`` is True.

Internal: ``NativeIntrinsics``, ``NativeFrame`` and ``NativeCatalogue`` here are the native twins the evaluator
works on; the public names are ``mdreg.Intrinsics``, ``mdreg.Frame`` and ``mdreg.Catalogue``
(``mdreg.load_pcd`` / ``save_pcd`` / ``ingest`` / ``rotate`` / ``verify`` wrap this module).
"""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

from .errors import Error as Error

__version__: str
has_eval: bool

class NativeIntrinsics:
    fx: float  # px
    fy: float  # px
    cx: float  # px
    cy: float  # px
    def __init__(self, fx: float = ..., fy: float = ..., cx: float = ..., cy: float = ...) -> None: ...
    @property
    def K(self) -> npt.NDArray[np.float64]: ...
    def check(self) -> None: ...

class NativeFrame:
    """An organized RGB-D frame. ``xyz`` and ``rgb`` return copies; assigning replaces the pixels."""
    def __init__(
        self, xyz: npt.ArrayLike, rgb: Optional[npt.ArrayLike] = None, intrinsics: NativeIntrinsics = ...
    ) -> None: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    intrinsics: NativeIntrinsics
    xyz: npt.NDArray[np.float32]
    rgb: npt.NDArray[np.uint8]
    def count_valid(self) -> int: ...

def load_pcd(path: str, intrinsics: NativeIntrinsics = ...) -> NativeFrame: ...
@overload
def save_pcd(path: str, frame: NativeFrame, format: str = "binary_compressed") -> None: ...
@overload
def save_pcd(
    path: str, xyz: npt.ArrayLike, rgb: Optional[npt.ArrayLike] = None, format: str = "binary_compressed"
) -> None: ...

class NativeSampleInfo:
    @property
    def scene(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def rotation_deg(self) -> float: ...
    @property
    def reference_angle_deg(self) -> float: ...
    @property
    def gt(self) -> str: ...  # "exact" | "estimated"
    @property
    def kind(self) -> str: ...  # "rotation" | "view"
    @property
    def overlap(self) -> float: ...  # view samples; NaN for rotation samples
    @property
    def id(self) -> str: ...

class SceneRecord:
    name: str
    a: NativeFrame
    b: NativeFrame
    b_origin: str  # "captured" | "synthesized"
    gt: str
    is_static: bool
    T_b_from_a: npt.NDArray[np.float64]  # (4, 4)
    meta: Dict[str, Any]
    def __init__(self) -> None: ...

class SampleRecord:
    scene: str
    name: str
    rotation_deg: float
    reference_angle_deg: float
    gt: str
    frame: NativeFrame
    image_mask: npt.NDArray[np.uint8]  # (H, W)
    H_sample_from_a: npt.NDArray[np.float64]  # (3, 3)
    T_sample_from_a: npt.NDArray[np.float64]  # (4, 4)
    @property
    def kind(self) -> str: ...  # "rotation" | "view"
    @property
    def overlap(self) -> float: ...  # view samples; NaN for rotation samples
    @property
    def id(self) -> str: ...
    def __init__(self) -> None: ...

class NativeCatalogue:
    """The C++ reader (read-only), the one mdreg-eval uses."""
    def __init__(self, path: str) -> None: ...
    @property
    def path(self) -> str: ...
    def attributes(self) -> Dict[str, Any]: ...
    def scenes(self) -> List[str]: ...
    def has_scene(self, name: str) -> bool: ...
    def load_scene(self, name: str, with_frames: bool = True) -> SceneRecord: ...
    def samples(self, scene: str = "") -> List[NativeSampleInfo]: ...
    @overload
    def load_sample(self, id: str) -> SampleRecord: ...
    @overload
    def load_sample(self, scene: str, name: str) -> SampleRecord: ...

# The library functions behind mdreg-dataset (dataset/include/mdreg/commands.hpp, tum.hpp). `config`
# holds the keys of `mdreg-dataset ingest|rotate|view|import-tum --dump-config` without the
# section; progress(done, total) returns False to stop; the GIL is released while they work.
ProgressFn = Optional[Callable[[int, int], Optional[bool]]]
DEFAULT_LOCK_TIMEOUT_S: float
DEFAULT_THREADS: int

def capture_sources(dir: str) -> List[Tuple[str, str, str, str]]: ...
def default_config(command: str) -> str: ...
def ingest(
    catalogue: str,
    sources: List[Tuple[str, str, str, str]],
    config: Dict[str, Any],
    replace: bool,
    lock_timeout_s: float,
    command_line: str,
    progress: ProgressFn,
) -> Dict[str, Any]: ...
def rotate(
    catalogue: str,
    scenes: List[str],
    config: Dict[str, Any],
    threads: int,
    replace: bool,
    lock_timeout_s: float,
    progress: ProgressFn,
) -> Dict[str, Any]: ...
def view(
    catalogue: str,
    scenes: List[str],
    config: Dict[str, Any],
    threads: int,
    replace: bool,
    lock_timeout_s: float,
    progress: ProgressFn,
) -> Dict[str, Any]: ...
def import_tum(
    catalogue: str,
    root: str,
    scene_prefix: str,
    config: Dict[str, Any],
    replace: bool,
    allow_outside_root: bool,
    lock_timeout_s: float,
    command_line: str,
    progress: ProgressFn,
) -> Dict[str, Any]: ...
def verify(catalogue: str, progress: ProgressFn) -> Dict[str, Any]: ...

class EvalOptions:
    """Evaluator configuration; keys and defaults are mdreg::EvalConfig::Defaults()' (see keys())."""
    def __init__(self, **options: Any) -> None: ...
    @staticmethod
    def defaults() -> EvalOptions: ...
    @staticmethod
    def from_file(path: str) -> EvalOptions: ...
    @staticmethod
    def from_dict(config: Dict[str, Any]) -> EvalOptions: ...
    @staticmethod
    def from_json(text: str) -> EvalOptions: ...
    @staticmethod
    def keys() -> List[str]: ...
    def set(self, key: str, value: Any) -> None: ...
    def __getitem__(self, key: str) -> Any: ...
    def __setitem__(self, key: str, value: Any) -> None: ...
    def to_dict(self) -> Dict[str, Any]: ...
    def to_json(self) -> str: ...
    def to_toml(self) -> str: ...
    def check(self) -> None: ...

class MeasureResult:
    @property
    def measure_id(self) -> int: ...
    @property
    def measure(self) -> str: ...
    @property
    def ok(self) -> bool: ...
    @property
    def status(self) -> str: ...  # "ok" | "failed"
    @property
    def reason(self) -> str: ...
    @property
    def computed_rotation_deg(self) -> float: ...
    @property
    def error_deg(self) -> float: ...  # signed, wrapped to (-180, 180]
    @property
    def abs_error_deg(self) -> float: ...
    @property
    def correspondences(self) -> int: ...
    @property
    def inliers(self) -> int: ...
    @property
    def inlier_rate(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def seconds(self) -> float: ...
    @property
    def T_sample_from_a(self) -> npt.NDArray[np.float64]: ...
    @property
    def H_sample_from_a(self) -> npt.NDArray[np.float64]: ...
    @property
    def details(self) -> Dict[str, Any]: ...
    @property
    def details_json(self) -> str: ...

class SampleResult:
    @property
    def scene(self) -> str: ...
    @property
    def sample(self) -> str: ...
    @property
    def id(self) -> str: ...
    @property
    def gt(self) -> str: ...
    @property
    def rotation_deg(self) -> float: ...
    @property
    def reference_angle_deg(self) -> float: ...
    @property
    def measures(self) -> List[MeasureResult]: ...
    @property
    def seconds(self) -> float: ...
    @property
    def mdv_clusters(self) -> Optional[List[Any]]: ...
    def measure(self, name: str) -> MeasureResult: ...

class Evaluator:
    def __init__(self, options: Optional[EvalOptions] = None, threads: int = 1) -> None: ...
    def evaluate(self, scene: SceneRecord, sample: SampleRecord) -> SampleResult: ...
    def evaluate_sample(self, catalogue: NativeCatalogue, sample_id: str) -> SampleResult: ...
    def clear_cache(self) -> None: ...

class MeasureEstimate:
    measure_id: int
    measure: str
    modality: str
    ok: bool
    reason: str
    has_pose: bool
    T_b_from_a: np.ndarray
    H_b_from_a: np.ndarray
    rotation_deg: float
    keypoints_a: int
    keypoints_b: int
    correspondences: int
    inliers: int
    inlier_rate: float
    iterations: int
    seconds: float
    residual_rms: float
    inlier_spread: float
    random_seed: int
    matches_px: Tuple[np.ndarray, np.ndarray]
    matches_m: Tuple[np.ndarray, np.ndarray]
    details: Dict[str, Any]

class Registration:
    ok: bool
    reason: str
    pose_from: str
    T_b_from_a: np.ndarray
    measures: Dict[str, MeasureEstimate]
    seed_key: str
    random_seed: int
    motion: str
    provenance: Dict[str, Any]
    seconds: float
    def to_json(self) -> str: ...
    def __getitem__(self, name: str) -> MeasureEstimate: ...

class PreparedModel:
    frame: NativeFrame
    seconds: float

class NativeRegistrar:
    measures: List[str]
    def __init__(self, options: EvalOptions, threads: int = 1, pose_from: str = "") -> None: ...
    def prepare(self, a: NativeFrame) -> PreparedModel: ...
    def register(
        self,
        model: PreparedModel,
        b: NativeFrame,
        seed_key: str = "register",
        motion: str = "6dof",
        image_mask: Optional[np.ndarray] = None,
    ) -> Registration: ...

def evaluate_sample(
    catalogue: Union[str, "PathLike[str]", NativeCatalogue],
    sample_id: str,
    options: Optional[EvalOptions] = None,
    threads: int = 1,
) -> SampleResult: ...
def write_results(
    dir: str,
    results: List[SampleResult],
    catalogue: str,
    catalogue_id: str,
    options: EvalOptions,
    threads: int = 1,
    command_line: str = "",
    plugins: Optional[List[Dict[str, Any]]] = None,
    force: bool = False,
    shared: bool = True,
    protocols: List[str] = ...,
) -> None: ...
def summarize_results(results: List[SampleResult], protocols: List[str] = ...) -> Dict[str, List[Any]]: ...

# The descriptor registry (eval/include/mdreg/measures.hpp); mdreg.plugins wraps these.
descriptor_api_version: int

def register_descriptor2d(
    name: str, fn: Callable[[Any, Any], Any], provenance: Optional[Dict[str, Any]] = None, id: int = -1
) -> int: ...
def register_descriptor3d(
    name: str, fn: Callable[[Any, Any, Any], Any], provenance: Optional[Dict[str, Any]] = None, id: int = -1
) -> int: ...
def register_isolated_descriptor(
    name: str, modality: str, command: List[str], provenance: Optional[Dict[str, Any]] = None, id: int = -1
) -> int: ...
def _serve_descriptor(name: str, modality: str, fn: Callable[..., Any]) -> int: ...
def _serve_error(message: str) -> int: ...
def load_plugin(path: str) -> List[int]: ...
def measures() -> List[Dict[str, Any]]: ...

class _MetricsModule:
    """mdreg._core.metrics (bind_metrics.cpp), public as mdreg.metrics."""

    version: int
    def rotation_error_deg(self, R_est: npt.ArrayLike, R_gt: npt.ArrayLike) -> float: ...
    def translation_error_m(self, t_est: npt.ArrayLike, t_gt: npt.ArrayLike) -> float: ...
    def point_rmse_m(self, points: npt.ArrayLike, T_est: npt.ArrayLike, T_gt: npt.ArrayLike) -> float: ...
    def superglue_pose_error_deg(self, T_est: npt.ArrayLike, T_gt: npt.ArrayLike) -> float: ...
    def imc_pose_error_deg(self, T_est: npt.ArrayLike, T_gt: npt.ArrayLike) -> float: ...
    def information_matrix(self, correspondences: npt.ArrayLike) -> np.ndarray: ...
    def information_error_m2(self, T_est: npt.ArrayLike, T_gt: npt.ArrayLike, info: npt.ArrayLike) -> float: ...
    def pose_auc(self, errors_deg: List[float], thresholds_deg: List[float]) -> List[float]: ...
    def imc_accuracy(self, errors_deg: List[float], max_threshold_deg: int = 10) -> List[float]: ...
    def fraction_within(self, values: List[float], threshold: float) -> float: ...
    def fraction_below(self, values: List[float], threshold: float) -> float: ...
    def registration_recall(
        self, rre_deg: List[float], rte_m: List[float], max_rre_deg: float, max_rte_m: float
    ) -> float: ...
    def rotation_accuracy_10deg(self, rre_deg: List[float]) -> float: ...
    def match_accuracy(self, errors_px: List[float], thresholds_px: List[float]) -> List[float]: ...
    def inlier_ratio(self, distances_m: List[float], tau1_m: float = 0.1) -> float: ...
    def protocols(self) -> List[Dict[str, Any]]: ...
    def summarize(self, protocol: str, pairs: List[Dict[str, Any]]) -> Dict[str, float]: ...
    # bind_score.cpp: outside estimates scored by mdreg::Score
    def score_estimates(
        self, scene: SceneRecord, sample: SampleRecord, estimates: List[Dict[str, Any]], random_seed: int
    ) -> SampleResult: ...

metrics: _MetricsModule
