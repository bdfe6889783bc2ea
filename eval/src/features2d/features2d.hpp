// The 2D half of the evaluator: SIFT, SURF, ORB and BRISK features on the RGB image, brute-force
// matching with best-K, and a robust 2D motion fit (homography, similarity or affine) whose
// rotation about the optical axis is read as atan2(H10, H00).
//
// Internal to eval (OpenCV types allowed). Every function is deterministic (same inputs, same
// bits) and may be called concurrently from several threads.
#pragma once
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "estimate.hpp"
#include "mdreg/descriptor.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"
#include "options.hpp"

namespace mdreg::eval {

// The robust 2D fits and which methods each model supports (Model2DSupports: the one place).
enum class Model2D { kHomography, kSimilarity, kAffine };
// cv::RANSAC, cv::LMEDS, cv::RHO, and the USAC variants MAGSAC++ and PROSAC.
enum class Method2D { kRansac, kLmeds, kRho, kMagsac, kProsac };
// origin: the report's atan2(H10, H00); centroid: the local rotation at the inliers' centroid.
enum class AngleReading { kOrigin, kCentroid };
template <>
struct EnumNames<Model2D> {
  static constexpr const char* kNames[] = {"homography", "similarity", "affine"};
};
template <>
struct EnumNames<Method2D> {
  static constexpr const char* kNames[] = {"ransac", "lmeds", "rho", "magsac", "prosac"};
};
template <>
struct EnumNames<AngleReading> {
  static constexpr const char* kNames[] = {"origin", "centroid"};
};
// homography: every method; similarity: ransac, lmeds (OpenCV has no USAC or RHO fit for it);
// affine: all but rho.
bool Model2DSupports(Model2D model, Method2D method);
// `method` if the model supports it, else ransac (how MDv+ refits matches with its own model).
Method2D MethodFor(Model2D model, Method2D method);

// Detector/descriptor parameters per type (OpenCV's defaults, which the 2014 code used).
// What every 2D descriptor shares; each descriptor's own options are its section
// (features2d.sift, features2d.orb, ..., declared in its file under eval/src/measures/).
struct Features2DOptions {
  int mask_erode_px = 4;  // keypoints this close to the invalid area are dropped
  void Check() const;     // throws mdreg::Error naming the bad field
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("mask_erode_px", s.mask_erode_px);
  }
};

struct Features2D {
  std::vector<cv::KeyPoint> keypoints;  // in a canonical order (y, x, size, angle, response)
  cv::Mat descriptors;                  // row i describes keypoints[i]
  int norm_type = cv::NORM_L2;          // cv::NORM_L2 or cv::NORM_HAMMING
  double seconds = 0;                   // wall time of ComputeFeatures2D
};

// Runs one descriptor on an image: mdreg's side of every 2D descriptor, built-in or plugin.
// rgb: CV_8UC3, R G B. mask: CV_8UC1 of the same size (non-zero = image data) or empty (all
// valid); it is eroded by options.mask_erode_px and handed to the descriptor, and keypoints
// outside it (at their rounded position) are dropped. The keypoints are put in a canonical order.
// Throws mdreg::Error on bad input or options, and when the descriptor's output is malformed
// (a non-finite keypoint, a descriptor array of the wrong size, no dims); a textureless image
// gives no keypoints. The descriptor's own exceptions pass through.
Features2D ComputeFeatures2D(const Descriptor2D& descriptor, const cv::Mat& rgb, const cv::Mat& mask,
                             const Features2DOptions& options);

// For descriptors written with OpenCV: keypoints and descriptor rows as the interface returns them.
Features2DOut ToFeatures2DOut(const std::vector<cv::KeyPoint>& keypoints, const cv::Mat& descriptors,
                              DescriptorNorm norm);
// The interface's image as OpenCV matrices (no copy): RGB CV_8UC3, and the mask (empty if none).
cv::Mat RgbView(const Image2D& image);
cv::Mat MaskView(const Image2D& image);
cv::Mat GrayOf(const Image2D& image);
// An OpenCV detector-descriptor on the interface's image (gray, masked), as ToFeatures2DOut returns it.
Features2DOut DetectAndCompute(cv::Feature2D& detector, const Image2D& image, DescriptorNorm norm);

struct Match2DOptions {
  bool cross_check = true;   // keep (i, j) only if each is the other's nearest neighbour
  double lowe_ratio = 0.0;   // keep if d1 < ratio * d2 (0: off)
  std::size_t best_k = 100;  // keep the K smallest distances (0: all)
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("cross_check", s.cross_check);
    v("lowe_ratio", s.lowe_ratio);
    v("best_k", s.best_k);
  }
};

// Brute force, L2 or Hamming by norm_type; sorted by ascending distance (ties by a, then b),
// the best K kept. Correspondence.a indexes a.keypoints, .b indexes b.keypoints. Throws
// mdreg::Error if the two sides' descriptors are incompatible.
// mutual_all: when given, also every mutual nearest neighbour of all keypoints (no ratio test, no
// best-K; the hpatches protocol's matches), in A's keypoint order, from the same distances.
std::vector<Correspondence> MatchFeatures2D(const Features2D& a, const Features2D& b, const Match2DOptions& options,
                                            std::vector<Correspondence>* mutual_all = nullptr);

struct Ransac2DOptions {
  Model2D model = Model2D::kHomography;
  Method2D method = Method2D::kRansac;  // supported by the model (Model2DSupports)
  double threshold_px = 3.0;            // inlier reprojection threshold (the 2014 run's 0.1 is unstable)
  int max_iterations = 2000;
  double confidence = 0.995;
  // Seeds the USAC methods (magsac, prosac). OpenCV's ransac, lmeds and rho draw from a fixed
  // internal seed: deterministic, but not settable.
  std::uint64_t random_seed = 1;
  // similarity: rounds of closed-form least-squares refit on the inliers and re-classification
  // at threshold_px, until the inlier set is stable (0: OpenCV's result as it is).
  int refine_iterations = 5;
  // origin: rotation_deg = atan2(H10, H00), the report's reading (the local rotation at pixel
  // (0, 0)); centroid: the rotation of H's local Jacobian at the inliers' centroid. Same for
  // similarity and affine; for a noisy homography the centroid reading is about 2x closer.
  AngleReading angle_reading = AngleReading::kOrigin;
  void Check() const;
  Json ToJson() const { return FieldsToJson(*this); }
  // random_seed is not a configuration field: the evaluator derives it per sample and measure.
  template <class Self, class Visitor>
  static void VisitFields(Self& s, Visitor&& v) {
    v("model", s.model);
    v("method", s.method);
    v("threshold_px", s.threshold_px);
    v("max_iterations", s.max_iterations);
    v("confidence", s.confidence);
    v("refine_iterations", s.refine_iterations);
    v("angle_reading", s.angle_reading);
  }
};

// Fits the model to pairs pts_a[i] -> pts_b[i]. H_sample_from_a is normalised (H22 = 1); for
// similarity and affine the 2x3 is lifted to 3x3. rotation_deg = atan2(H10, H00) (or at the
// centroid, see angle_reading). residual_rms: px over the inliers; inlier_spread: RMS distance
// (px) of the inlier a-points from their centroid. iterations stays 0 (OpenCV does not report
// it). details: model, method, scale, rotation_at_origin_deg, rotation_at_centroid_deg,
// refine_rounds (similarity).
// Too few pairs, a degenerate configuration or no model: ok = false with a reason (never throws
// for bad data; throws mdreg::Error for bad options or pts_a/pts_b of different sizes).
Estimate EstimateMotion2D(const std::vector<cv::Point2f>& pts_a, const std::vector<cv::Point2f>& pts_b,
                          const Ransac2DOptions& options);

// Match + fit for one descriptor. seconds: matching and fitting only (features carry their own
// seconds); details adds matches, match_seconds, fit_seconds, features_seconds_b.
Estimate RunDescriptor2D(int measure_id, const Features2D& a, const Features2D& b, const Match2DOptions& match_options,
                         const Ransac2DOptions& ransac_options);
// The fit alone, on matches from MatchFeatures2D: matches are computed once per descriptor and
// fitted by several models (the 2D measures, MDv+'s votes, MD2dR).
Estimate FitDescriptor2D(int measure_id, const Features2D& a, const Features2D& b,
                         const std::vector<Correspondence>& matches, const Ransac2DOptions& ransac_options);

// One point pair of the MD2dR input; `source` is the position of its descriptor in the lists.
struct PointPair2D {
  cv::Point2f a, b;
  float distance = 0;
  int source = -1;
};

// MD2dR's input: each descriptor's best-K correspondences, sorted per descriptor, concatenated
// in list order; a point pair (same a and b coordinates) already present is kept once.
std::vector<PointPair2D> Md2dRInput(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                                    const Match2DOptions& match_options);

// The same from matches already computed (matches[i]: MatchFeatures2D(*a[i], *b[i])).
std::vector<PointPair2D> Md2dRInput(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                                    const std::vector<std::vector<Correspondence>>& matches);
Estimate FitMd2dR(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                  const std::vector<std::vector<Correspondence>>& matches, const Ransac2DOptions& ransac_options);

// One fit over Md2dRInput. a[i] and b[i] must be the same descriptor type. details adds
// pairs_per_descriptor (after duplicate removal) and fit_seconds.
Estimate RunMd2dR(const std::vector<const Features2D*>& a, const std::vector<const Features2D*>& b,
                  const Match2DOptions& match_options, const Ransac2DOptions& ransac_options);

// OpenCV's log: errors only when quiet, else warnings too (both on stderr; never its info lines,
// which OpenCV writes to stdout).
void SetOpenCvLogQuiet(bool quiet);

// OpenCV's own parallelism (its TBB arena, process-wide): at most `threads`, so that a run at
// --threads 1 uses one core for the 2D features too. OpenCV's results do not depend on it.
void SetOpenCvThreads(int threads);

// Image helpers from the core Frame: rgb as CV_8UC3 (R G B, a copy) and the gray image.
cv::Mat RgbMat(const Frame& frame);
cv::Mat GrayMat(const Frame& frame);
// CV_8UC1 mask of the pixels of an image rotated by rotation_deg about the principal point
// (mdreg::RotateFrame's motion, H = K Rz K^-1) that come from inside the source image: 255 there,
// 0 in the empty corners. rotation_deg = 0 gives all 255.
cv::Mat RotatedImageMask(const Intrinsics& intrinsics, int width, int height, double rotation_deg);

}  // namespace mdreg::eval
