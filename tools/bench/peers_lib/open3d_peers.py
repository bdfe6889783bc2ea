"""Open3D's global registration as its tutorial sets it up: voxel downsample, normals, FPFH,
registration_ransac_based_on_feature_matching (mutual filter, edge-length and distance checkers),
and optionally the point-to-plane ICP refinement users add after it.

Tutorial rules of thumb, all from one voxel size: normal radius 2 voxels (max 30 neighbours),
FPFH radius 5 voxels (max 100), RANSAC distance 1.5 voxels, ICP distance 0.4 voxels. The voxel is
mdreg's leaf size (0.01 m). ICP runs on the downsampled clouds, which carry the normals.
Source = scene A, target = the sample, so the result is T_sample_from_a: the same call serves
rotation samples (scored by its in-plane angle) and view samples (scored as a 6-DoF pose).
"""

import dataclasses

import numpy as np
import open3d as o3d

from .timing import Stopwatch
from .angles import angle_from_t_deg
from .catalogue import valid_points

reg = o3d.pipelines.registration
METHODS = ("o3d-FPFH-RANSAC", "o3d-FPFH-RANSAC+ICP")


@dataclasses.dataclass
class Open3dOptions:
    voxel_m: float = 0.01
    normal_radius_voxels: float = 2.0
    normal_max_nn: int = 30
    feature_radius_voxels: float = 5.0
    feature_max_nn: int = 100
    ransac_distance_voxels: float = 1.5
    edge_length_similarity: float = 0.9
    ransac_max_iterations: int = 100000  # RANSACConvergenceCriteria as in the tutorial
    ransac_confidence: float = 0.999
    icp_distance_voxels: float = 0.4
    icp_max_iterations: int = 30  # Open3D's default ICPConvergenceCriteria
    random_seed: int = 1  # o3d.utility.random.seed before each RANSAC

    def check(self):
        if not self.voxel_m > 0:
            raise ValueError(f"voxel_m must be > 0, got {self.voxel_m}")
        for name in ("normal_radius_voxels", "feature_radius_voxels", "ransac_distance_voxels", "icp_distance_voxels"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclasses.dataclass
class _Prepared:
    cloud: object
    fpfh: object
    points: int
    time: object  # Lap


def _prepare(xyz, o):
    watch = Stopwatch()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(valid_points(xyz)))
    down = pcd.voxel_down_sample(o.voxel_m)
    down.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=o.voxel_m * o.normal_radius_voxels, max_nn=o.normal_max_nn)
    )
    fpfh = reg.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=o.voxel_m * o.feature_radius_voxels, max_nn=o.feature_max_nn)
    )
    return _Prepared(down, fpfh, len(down.points), watch.lap())


class Open3dPeer:
    """Both Open3D methods on one scene: model (A) features once, then one call per sample."""

    def __init__(self, xyz_a, options=None):
        self.options = options or Open3dOptions()
        self.options.check()
        self.model = _prepare(xyz_a, self.options)

    def run(self, xyz, matches=False):
        """Both methods on one sample. matches: also the FPFH matches, for scoring (untimed):
        match_m, the correspondences RANSAC is given (Open3D's correspondences_from_features with the
        mutual filter, as registration_ransac_based_on_feature_matching forms them: mutual nearest
        neighbours, or every nearest neighbour when fewer than its 10 % are mutual), and mutual_m,
        every mutual nearest neighbour (consistency ratio 0: never the fallback), as (A's, the
        sample's) positions of the downsampled points."""
        o = self.options
        sample = _prepare(xyz, o)
        dist = o.voxel_m * o.ransac_distance_voxels
        watch = Stopwatch()
        o3d.utility.random.seed(o.random_seed)
        ransac = reg.registration_ransac_based_on_feature_matching(
            self.model.cloud,
            sample.cloud,
            self.model.fpfh,
            sample.fpfh,
            True,
            dist,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [
                reg.CorrespondenceCheckerBasedOnEdgeLength(o.edge_length_similarity),
                reg.CorrespondenceCheckerBasedOnDistance(dist),
            ],
            reg.RANSACConvergenceCriteria(o.ransac_max_iterations, o.ransac_confidence),
        )
        ransac_t = watch.lap()
        base = {
            "points_a": self.model.points,
            "points_b": sample.points,
            "features_b_seconds": sample.time.wall_s,
            "ransac_seconds": ransac_t.wall_s,
        }
        out = {}
        ok = len(ransac.correspondence_set) >= 3 and ransac.fitness > 0
        out[METHODS[0]] = self._row(ok, "RANSAC found no model", ransac, sample.time + ransac_t, base)
        if not ok:
            out[METHODS[1]] = self._row(False, "RANSAC found no model", ransac, sample.time + ransac_t, base)
            return self._with_matches(out, sample) if matches else out
        watch = Stopwatch()
        icp = reg.registration_icp(
            self.model.cloud,
            sample.cloud,
            o.voxel_m * o.icp_distance_voxels,
            ransac.transformation,
            reg.TransformationEstimationPointToPlane(),
            reg.ICPConvergenceCriteria(max_iteration=o.icp_max_iterations),
        )
        icp_t = watch.lap()
        ok_icp = len(icp.correspondence_set) >= 3 and icp.fitness > 0
        out[METHODS[1]] = self._row(
            ok_icp,
            "ICP kept no correspondence",
            icp,
            sample.time + ransac_t + icp_t,
            dict(base, icp_seconds=icp_t.wall_s, icp_iterations_max=self.options.icp_max_iterations),
        )
        return self._with_matches(out, sample) if matches else out

    def _with_matches(self, out, sample):
        a = np.asarray(self.model.cloud.points)
        b = np.asarray(sample.cloud.points)

        def positions(pairs):
            ij = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
            return a[ij[:, 0]], b[ij[:, 1]]

        given = positions(reg.correspondences_from_features(self.model.fpfh, sample.fpfh, True))
        mutual = positions(reg.correspondences_from_features(self.model.fpfh, sample.fpfh, True, 0.0))
        for m in METHODS:  # ICP refines RANSAC's pose: both rows were fitted from the same matches
            out[m] = dict(out[m], match_m=given, mutual_m=mutual)
        return out

    def _row(self, ok, reason, result, lap, details):
        T = np.asarray(result.transformation)
        details = dict(
            details,
            fitness=float(result.fitness),
            inlier_rmse_m=float(result.inlier_rmse),
            correspondences=len(result.correspondence_set),
        )
        if ok:
            details["T_sample_from_a"] = T.tolist()
        return {
            "status": "ok" if ok else "failed",
            "reason": "" if ok else reason,
            "computed_rotation_deg": angle_from_t_deg(T) if ok else float("nan"),
            "T": T if ok else None,
            "time": lap,
            "model_time": self.model.time,
            "details": details,
        }
