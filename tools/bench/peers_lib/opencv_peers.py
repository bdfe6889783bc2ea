"""OpenCV's Python pipeline as a user would set it up: detector + descriptor, cross-checked
brute-force matching, best-K by distance, then
- rotation samples: cv2.findHomography (RANSAC or USAC MAGSAC++); the rotation is read from H as
  atan2(H10, H00) of H / H22;
- 6-DoF samples (view, pair, pair_rotation): cv2.solvePnPRansac with USAC MAGSAC++ (flags=cv2.USAC_MAGSAC), A's
  keypoints lifted with A's depth (z of the keypoint's nearest pixel, back-projected through K at
  the keypoint's sub-pixel position) against the sample's keypoints; the pose is T_sample_from_a.

The model side is scene A's image (computed once per scene); the sample side is the sample's
image, with detection restricted to its image_mask (eroded, so that the black border the rotation
leaves, and the edges of a view's disocclusions, do not produce keypoints). The same options
(best K, threshold, iterations, confidence, seed) serve both estimators.
"""

import dataclasses

import cv2
import numpy as np

from .timing import Lap, Stopwatch
from .angles import angle_from_h_deg
from .catalogue import lift

DETECTORS = ("SIFT", "ORB", "BRISK", "AKAZE")
ESTIMATORS = {"RANSAC": cv2.RANSAC, "MAGSAC": cv2.USAC_MAGSAC}
VIEW_ESTIMATOR = "PnP-MAGSAC"  # solvePnPRansac(flags=cv2.USAC_MAGSAC)


@dataclasses.dataclass
class OpenCvOptions:
    best_k: int = 100  # correspondences kept, sorted by descriptor distance
    threshold_px: float = 3.0  # reprojection threshold of findHomography (OpenCV's default)
    max_iters: int = 2000  # findHomography's default
    confidence: float = 0.995  # findHomography's default
    mask_erode_px: int = 5  # erosion of the sample's image_mask before detection
    random_seed: int = 1  # cv2.setRNGSeed before each estimate

    def check(self):
        if self.best_k < 4:
            raise ValueError(f"best_k must be >= 4, got {self.best_k}")
        if not self.threshold_px > 0:
            raise ValueError(f"threshold_px must be > 0, got {self.threshold_px}")
        if self.mask_erode_px < 0:
            raise ValueError(f"mask_erode_px must be >= 0, got {self.mask_erode_px}")


def method_names():
    """Methods on rotation samples (homography)."""
    return [f"cv-{d}-{e}" for d in DETECTORS for e in ESTIMATORS]


def view_method_names():
    """Methods on view samples (6-DoF, PnP)."""
    return [f"cv-{d}-{VIEW_ESTIMATOR}" for d in DETECTORS]


def _create(name):
    # OpenCV 5 moved BRISK and AKAZE to xfeatures2d (contrib); 4.x has them in cv2.
    factory = getattr(cv2, f"{name}_create", None)
    if factory is None and hasattr(cv2, "xfeatures2d"):
        factory = getattr(cv2.xfeatures2d, f"{name}_create", None)
    if factory is None:
        raise RuntimeError(f"this OpenCV ({cv2.__version__}) has no {name}")
    return factory()


def _norm(name):
    return cv2.NORM_L2 if name == "SIFT" else cv2.NORM_HAMMING


@dataclasses.dataclass
class _Features:
    points: np.ndarray  # N x 2 float32 (px)
    descriptors: object
    time: object  # Lap


def _detect(detector, gray, mask):
    watch = Stopwatch()
    kps, desc = detector.detectAndCompute(gray, mask)
    pts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
    return _Features(pts, desc, watch.lap())


class OpenCvPeer:
    """All OpenCV methods on one scene: model features once, then one call per sample.

    xyz_a and K (3 x 3) are needed for view samples only (run_view)."""

    def __init__(self, rgb_a, options=None, xyz_a=None, K=None):
        self.options = options or OpenCvOptions()
        self.options.check()
        self.detectors = {d: _create(d) for d in DETECTORS}
        self.matchers = {d: cv2.BFMatcher(_norm(d), crossCheck=True) for d in DETECTORS}
        gray_a = cv2.cvtColor(np.ascontiguousarray(rgb_a), cv2.COLOR_RGB2GRAY)
        self.model = {d: _detect(self.detectors[d], gray_a, None) for d in DETECTORS}
        self.K = None if K is None else np.asarray(K, dtype=np.float64)
        self.lifted = None
        if xyz_a is not None and K is not None:
            watch = Stopwatch()
            self.lifted = {d: lift(self.model[d].points, xyz_a, self.K) for d in DETECTORS}
            share = watch.lap()
            share = Lap(share.wall_s / len(DETECTORS), share.cpu_s / len(DETECTORS))
            for d in DETECTORS:  # lifting is model-side work
                self.model[d] = dataclasses.replace(self.model[d], time=self.model[d].time + share)

    def _sample_side(self, rgb, image_mask):
        """Grey image and eroded detection mask of a sample, and the time they took."""
        watch = Stopwatch()
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        mask = (np.asarray(image_mask) > 0).astype(np.uint8) * 255
        if self.options.mask_erode_px > 0:
            k = 2 * self.options.mask_erode_px + 1
            mask = cv2.erode(mask, np.ones((k, k), np.uint8))
        prep = watch.lap()  # shared by all detectors: split evenly
        return gray, mask, Lap(prep.wall_s / len(DETECTORS), prep.cpu_s / len(DETECTORS))

    def _match(self, d, gray, mask):
        """Sample features of detector d, the best-K cross-checked matches A -> sample, and the
        time of detection and matching."""
        sample = _detect(self.detectors[d], gray, mask)
        model = self.model[d]
        watch = Stopwatch()
        matches = []
        if (
            model.descriptors is not None
            and sample.descriptors is not None
            and len(model.points)
            and len(sample.points)
        ):
            matches = sorted(self.matchers[d].match(model.descriptors, sample.descriptors), key=lambda m: m.distance)[
                : self.options.best_k
            ]
        return sample, matches, sample.time + watch.lap()

    def _matched(self, rgb, image_mask):
        """Per detector of one sample: (detector, sample features, model features, matches, time
        of the sample side so far: its share of the preparation, detection and matching)."""
        gray, mask, share = self._sample_side(rgb, image_mask)
        for d in DETECTORS:
            sample, matches, match_t = self._match(d, gray, mask)
            yield d, sample, self.model[d], matches, share + match_t

    def run(self, rgb, image_mask):
        """Rotation samples. Returns {method: dict(status, reason, computed_rotation_deg, time,
        model_time, details)} with time the sample's own work (Lap) and model_time scene A's
        (computed once per scene)."""
        o = self.options
        out = {}
        for d, sample, model, matches, match_t in self._matched(rgb, image_mask):
            src = np.array([model.points[m.queryIdx] for m in matches], np.float32).reshape(-1, 1, 2)
            dst = np.array([sample.points[m.trainIdx] for m in matches], np.float32).reshape(-1, 1, 2)
            for e, flag in ESTIMATORS.items():
                details = {
                    "keypoints_a": int(len(model.points)),
                    "keypoints_b": int(len(sample.points)),
                    "correspondences": len(matches),
                    "estimator": e,
                }
                watch = Stopwatch()
                status, reason, angle = "failed", "", float("nan")
                if len(matches) < 4:
                    reason = f"{len(matches)} correspondences (< 4)"
                else:
                    cv2.setRNGSeed(o.random_seed)
                    H, inl = cv2.findHomography(
                        src, dst, flag, o.threshold_px, maxIters=o.max_iters, confidence=o.confidence
                    )
                    if H is None or H.shape != (3, 3) or not np.all(np.isfinite(H)) or H[2, 2] == 0:
                        reason = "findHomography found no model"
                    else:
                        status = "ok"
                        angle = angle_from_h_deg(H)
                        details["inliers"] = int(inl.sum()) if inl is not None else -1
                        details["H_sample_from_a"] = (H / H[2, 2]).tolist()
                est_t = watch.lap()
                out[f"cv-{d}-{e}"] = {
                    "status": status,
                    "reason": reason,
                    "computed_rotation_deg": angle,
                    "time": match_t + est_t,
                    "model_time": model.time,
                    "details": details,
                }
        return out

    def run_view(self, rgb, image_mask):
        """View samples: the 6-DoF pose by PnP. Returns {method: dict(status, reason, T (4 x 4 or
        None), time, model_time, details, match_px (A's and the sample's pixels of every best-K
        match, those without depth included, for scoring))}."""
        if self.lifted is None:
            raise ValueError("run_view needs the OpenCvPeer made with xyz_a and K")
        o = self.options
        out = {}
        for d, sample, model, matches, match_t in self._matched(rgb, image_mask):
            watch = Stopwatch()
            obj = np.array([self.lifted[d][m.queryIdx] for m in matches], np.float64).reshape(-1, 3)
            px_a = np.array([model.points[m.queryIdx] for m in matches], np.float64).reshape(-1, 2)
            img = np.array([sample.points[m.trainIdx] for m in matches], np.float64).reshape(-1, 2)
            all_img = img
            keep = np.all(np.isfinite(obj), axis=1)
            obj, img = obj[keep], img[keep]
            details = {
                "keypoints_a": int(len(model.points)),
                "keypoints_b": int(len(sample.points)),
                "correspondences": len(matches),
                "lifted": int(len(obj)),
                "estimator": VIEW_ESTIMATOR,
            }
            status, reason, T = "failed", "", None
            if len(obj) < 4:  # P3P samples plus one to choose among its solutions
                reason = f"{len(obj)} correspondences with depth (< 4)"
            else:
                cv2.setRNGSeed(o.random_seed)
                ok, rvec, tvec, inl = cv2.solvePnPRansac(
                    obj,
                    img,
                    self.K,
                    None,
                    iterationsCount=o.max_iters,
                    reprojectionError=o.threshold_px,
                    confidence=o.confidence,
                    flags=cv2.USAC_MAGSAC,
                )
                if not ok or rvec is None or not np.all(np.isfinite(rvec)) or not np.all(np.isfinite(tvec)):
                    reason = "solvePnPRansac found no model"
                else:
                    status = "ok"
                    T = np.eye(4)
                    T[:3, :3] = cv2.Rodrigues(rvec)[0]
                    T[:3, 3] = np.asarray(tvec, dtype=np.float64).ravel()
                    details["inliers"] = int(len(inl)) if inl is not None else -1
                    details["T_sample_from_a"] = T.tolist()
            est_t = watch.lap()
            out[f"cv-{d}-{VIEW_ESTIMATOR}"] = {
                "status": status,
                "reason": reason,
                "T": T,
                "time": match_t + est_t,
                "model_time": model.time,
                "details": details,
                # every best-K match, with depth or not, for scoring (ir_gt counts one without
                # depth wrong, as mdreg counts its own)
                "match_px": (px_a, all_img),
            }
        return out
