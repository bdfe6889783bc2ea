// SURF from the paper (Bay et al. 2008); see surf.hpp for the conventions.
#include "surf/surf.hpp"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <sstream>
#include <string>

#include "mdreg/error.hpp"

namespace mdreg::eval {

namespace {

constexpr double kPi = 3.14159265358979323846;

template <typename T>
std::string Str(const T& value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

void Fail(const std::string& field, const std::string& value, const std::string& why) {
  throw Error("features2d.surf." + field + " = " + value + ": " + why);  // SURF's options section
}

// Sums over axis-aligned boxes in O(1). Doubles hold every sum of an 8-bit image exactly.
class Integral {
 public:
  explicit Integral(const cv::Mat& image) {
    cv::integral(image, sum_, CV_64F);
    data_ = sum_.ptr<double>();
    stride_ = static_cast<int>(sum_.step1());
    width_ = image.cols;
    height_ = image.rows;
  }
  int width() const { return width_; }
  int height() const { return height_; }
  // Sum of pixels x0 <= x < x0 + w, y0 <= y < y0 + h; the box must lie inside the image.
  double Box(int x0, int y0, int w, int h) const {
    const double* top = data_ + static_cast<std::ptrdiff_t>(y0) * stride_ + x0;
    const double* bottom = top + static_cast<std::ptrdiff_t>(h) * stride_;
    return bottom[w] - bottom[0] - top[w] + top[0];
  }
  bool Inside(int x0, int y0, int w, int h) const {
    return x0 >= 0 && y0 >= 0 && x0 + w <= width_ && y0 + h <= height_;
  }
  // The integral over (-0.5, -0.5)..(x, y) in continuous coordinates, where pixel (i, j) covers
  // [i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]: bilinear in the table, exactly, since the image is
  // constant over each pixel. (x, y) must lie in [-0.5, width - 0.5] x [-0.5, height - 0.5].
  double At(double x, double y) const {
    const double u = x + 0.5, v = y + 0.5;
    const int c = std::min(static_cast<int>(u), width_ - 1);
    const int r = std::min(static_cast<int>(v), height_ - 1);
    const double fu = u - c, fv = v - r;
    const double* p = data_ + static_cast<std::ptrdiff_t>(r) * stride_ + c;
    return (1.0 - fv) * ((1.0 - fu) * p[0] + fu * p[1]) + fv * ((1.0 - fu) * p[stride_] + fu * p[stride_ + 1]);
  }
  bool InsideContinuous(double x0, double y0, double x1, double y1) const {
    return x0 >= -0.5 && y0 >= -0.5 && x1 <= width_ - 0.5 && y1 <= height_ - 0.5;
  }

 private:
  cv::Mat sum_;
  const double* data_ = nullptr;
  int stride_ = 0;
  int width_ = 0;
  int height_ = 0;
};

// The box-filter approximations of Dxx, Dyy, Dxy for side L (odd, multiple of 3) centred on
// pixel (x, y); each lobe is l = L / 3 long. The caller ensures the filter fits in the image.
struct Hessian {
  double dxx, dyy, dxy;
};
inline Hessian BoxHessian(const Integral& in, int x, int y, int filter) {
  const int l = filter / 3;
  const int half = (filter - 1) / 2;
  const int wide = 2 * l - 1;  // the lobes' extent across the derivative direction
  // Dyy: +1 -2 +1 lobes stacked along y = the whole column minus 3 times the middle lobe.
  const double dyy = in.Box(x - l + 1, y - half, wide, filter) - 3.0 * in.Box(x - l + 1, y - half + l, wide, l);
  const double dxx = in.Box(x - half, y - l + 1, filter, wide) - 3.0 * in.Box(x - half + l, y - l + 1, l, wide);
  // Dxy: four l x l lobes around the centre, one pixel apart; + on the diagonal where x y > 0.
  const double dxy =
      in.Box(x - l, y - l, l, l) + in.Box(x + 1, y + 1, l, l) - in.Box(x + 1, y - l, l, l) - in.Box(x - l, y + 1, l, l);
  // Scale normalisation by the filter area (the paper), times a gain of 5: L^2 / 5 is the lobe
  // area OpenCV divides Dxx and Dyy by at L = 15, the first size where maxima are found, so that
  // hessian_threshold reads as OpenCV's there; unlike OpenCV's per-lobe areas it stays exactly
  // proportional to L^2, and one gain for all three keeps the paper's weight 0.9 valid (OpenCV
  // divides Dxy by a smaller area). On the Kinect grabber frame, thresholds 100/300/500 give
  // 441/233/162 keypoints here and 376/197/140 with OpenCV's per-lobe areas in this pyramid.
  const double norm = 5.0 / (static_cast<double>(filter) * filter);
  return {dxx * norm, dyy * norm, dxy * norm};
}

// One scale of the fast-Hessian pyramid: det(H) on the grid x = c step, y = r step.
struct Layer {
  int filter = 0;  // L, px
  int step = 0;    // px
  int cols = 0, rows = 0;
  std::vector<float> det;  // rows x cols; 0 where the filter does not fit
  float At(int r, int c) const { return det[static_cast<std::size_t>(r) * cols + c]; }
};

Layer ComputeLayer(const Integral& in, int filter, int step) {
  Layer layer;
  layer.filter = filter;
  layer.step = step;
  layer.cols = (in.width() - 1) / step + 1;
  layer.rows = (in.height() - 1) / step + 1;
  layer.det.assign(static_cast<std::size_t>(layer.rows) * layer.cols, 0.0f);
  const int half = (filter - 1) / 2;
  const int c0 = (half + step - 1) / step, c1 = (in.width() - 1 - half) / step;
  const int r0 = (half + step - 1) / step, r1 = (in.height() - 1 - half) / step;
  for (int r = r0; r <= r1; ++r) {
    float* row = &layer.det[static_cast<std::size_t>(r) * layer.cols];
    for (int c = c0; c <= c1; ++c) {
      const Hessian h = BoxHessian(in, c * step, r * step, filter);
      // 0.9 balances the box approximation of Dxy against Dxx and Dyy (the paper's weight w).
      row[c] = static_cast<float>(h.dxx * h.dyy - 0.81 * h.dxy * h.dxy);
    }
  }
  return layer;
}

struct Candidate {
  cv::KeyPoint keypoint;
  std::size_t order = 0;  // detection order, for a deterministic tie-break
};

// 3x3x3 maxima of the middle layer `mid` between `below` and `above`, interpolated.
void FindMaxima(const Integral& in, const Integral* mask, const Layer& below, const Layer& mid, const Layer& above,
                int octave, double threshold, std::vector<Candidate>* out) {
  const int step = mid.step;
  // Every neighbour must hold a response of the largest filter.
  const int half = (above.filter - 1) / 2;
  const int c0 = (half + step - 1) / step + 1, c1 = (in.width() - 1 - half) / step - 1;
  const int r0 = (half + step - 1) / step + 1, r1 = (in.height() - 1 - half) / step - 1;
  const Layer* layers[3] = {&below, &mid, &above};
  const float thr = static_cast<float>(threshold);
  for (int r = r0; r <= r1; ++r) {
    for (int c = c0; c <= c1; ++c) {
      const float v = mid.At(r, c);
      if (v <= thr) continue;
      bool is_max = true;
      // Plateaus: strictly greater than neighbours scanned before, at least equal to the rest,
      // so that exactly one of two equal neighbours survives.
      for (int s = 0; s < 3 && is_max; ++s) {
        for (int dr = -1; dr <= 1 && is_max; ++dr) {
          for (int dc = -1; dc <= 1; ++dc) {
            if (s == 1 && dr == 0 && dc == 0) continue;
            const float n = layers[s]->At(r + dr, c + dc);
            const bool before = s < 1 || (s == 1 && (dr < 0 || (dr == 0 && dc < 0)));
            if (before ? !(v > n) : !(v >= n)) {
              is_max = false;
              break;
            }
          }
        }
      }
      if (!is_max) continue;

      // Sub-sample position from a quadratic fit in x, y on the detection layer, and scale from
      // a parabola through the three layers. The joint 3D fit (Brown and Lowe) lets the cross
      // terms drag the position: det(H) is far from quadratic across the coarse scale steps
      // (L 51 -> 75 in the third octave), and on Gaussian blobs at random sub-pixel centres the
      // joint fit was up to 1.9 px off, the separate fits at most 0.85 px (sigma 2.5..18).
      auto at = [&](int s, int dr, int dc) { return static_cast<double>(layers[s]->At(r + dr, c + dc)); };
      const double gx = 0.5 * (at(1, 0, 1) - at(1, 0, -1));
      const double gy = 0.5 * (at(1, 1, 0) - at(1, -1, 0));
      const double gs = 0.5 * (at(2, 0, 0) - at(0, 0, 0));
      const double dxx = at(1, 0, 1) + at(1, 0, -1) - 2.0 * v;
      const double dyy = at(1, 1, 0) + at(1, -1, 0) - 2.0 * v;
      const double dss = at(2, 0, 0) + at(0, 0, 0) - 2.0 * v;
      const double dxy = 0.25 * (at(1, 1, 1) - at(1, 1, -1) - at(1, -1, 1) + at(1, -1, -1));
      const double det2 = dxx * dyy - dxy * dxy;
      // A maximum needs a negative definite spatial Hessian and a concave scale profile.
      if (!(det2 > 0.0) || !(dxx < 0.0) || !(dss < 0.0)) continue;
      const double offset[3] = {-(dyy * gx - dxy * gy) / det2, -(dxx * gy - dxy * gx) / det2, -gs / dss};
      const double g[3] = {gx, gy, gs};
      // A fit that leaves the sampled cell is not a stable extremum.
      if (std::abs(offset[0]) > 1.0 || std::abs(offset[1]) > 1.0 || std::abs(offset[2]) > 1.0) {
        continue;
      }
      const double x = (c + offset[0]) * step;
      const double y = (r + offset[1]) * step;
      const double filter = mid.filter + offset[2] * (above.filter - mid.filter);
      if (mask != nullptr) {
        // The whole L x L filter support must be valid image.
        const int side = static_cast<int>(std::lround(filter));
        const int x0 = static_cast<int>(std::lround(x)) - side / 2;
        const int y0 = static_cast<int>(std::lround(y)) - side / 2;
        if (!mask->Inside(x0, y0, side, side) || mask->Box(x0, y0, side, side) < static_cast<double>(side) * side) {
          continue;
        }
      }
      const Hessian h = BoxHessian(in, c * step, r * step, mid.filter);
      Candidate candidate;
      candidate.keypoint.pt = cv::Point2f(static_cast<float>(x), static_cast<float>(y));
      candidate.keypoint.size = static_cast<float>(filter);
      candidate.keypoint.angle = 0.0f;
      candidate.keypoint.response =
          static_cast<float>(v + 0.5 * (g[0] * offset[0] + g[1] * offset[1] + g[2] * offset[2]));
      candidate.keypoint.octave = octave;
      candidate.keypoint.class_id = h.dxx + h.dyy > 0 ? 1 : -1;
      candidate.order = out->size();
      out->push_back(candidate);
    }
  }
}

// Haar wavelet responses of side `size` px centred on the continuous position (x, y): right
// minus left half and bottom minus top half. Evaluated on the continuous integral, so neither
// position nor size is rounded (rounding would turn with the image less faithfully than the
// keypoint does). False (no response) if the wavelet leaves the image.
inline bool Haar(const Integral& in, double x, double y, double size, double* dx, double* dy) {
  const double half = 0.5 * size;
  const double x0 = x - half, x1 = x + half, y0 = y - half, y1 = y + half;
  if (!in.InsideContinuous(x0, y0, x1, y1)) return false;
  const double a00 = in.At(x0, y0), a01 = in.At(x, y0), a02 = in.At(x1, y0);
  const double a10 = in.At(x0, y), a12 = in.At(x1, y);
  const double a20 = in.At(x0, y1), a21 = in.At(x, y1), a22 = in.At(x1, y1);
  // right - left = (a22 - a02 - a21 + a01) - (a21 - a01 - a20 + a00)
  *dx = a22 - a02 - 2.0 * a21 + 2.0 * a01 + a20 - a00;
  // bottom - top = (a22 - a12 - a20 + a10) - (a12 - a02 - a10 + a00)
  *dy = a22 - 2.0 * a12 - a20 + 2.0 * a10 + a02 - a00;
  return true;
}

// Sample offsets (in units of s) of the orientation disc of radius 6 s, with their Gaussian
// weights (sigma 2 s).
struct OrientationSample {
  int i, j;
  double weight;
};
const std::vector<OrientationSample>& OrientationSamples() {
  static const std::vector<OrientationSample> samples = [] {
    std::vector<OrientationSample> out;
    for (int j = -6; j <= 6; ++j) {
      for (int i = -6; i <= 6; ++i) {
        if (i * i + j * j > 36) continue;
        out.push_back({i, j, std::exp(-(i * i + j * j) / (2.0 * 2.0 * 2.0))});
      }
    }
    return out;
  }();
  return samples;
}

// Dominant direction in radians, atan2(dy, dx) with y down: the longest sum of the Haar
// response vectors over the windows of angle pi/3. Every window's content equals that of a
// window starting at one of the responses, so sweeping those starts is exact.
double DominantOrientation(const Integral& in, const cv::KeyPoint& kp) {
  const double s = 1.2 * kp.size / 9.0;
  const double haar = 4.0 * s;
  struct Response {
    double angle, dx, dy;
  };
  std::vector<Response> responses;
  responses.reserve(OrientationSamples().size());
  for (const OrientationSample& sample : OrientationSamples()) {
    double dx, dy;
    if (!Haar(in, kp.pt.x + sample.i * s, kp.pt.y + sample.j * s, haar, &dx, &dy)) continue;
    dx *= sample.weight;
    dy *= sample.weight;
    if (dx == 0.0 && dy == 0.0) continue;
    double angle = std::atan2(dy, dx);
    if (angle < 0) angle += 2.0 * kPi;
    responses.push_back({angle, dx, dy});
  }
  if (responses.empty()) return 0.0;
  std::sort(responses.begin(), responses.end(), [](const Response& a, const Response& b) { return a.angle < b.angle; });
  const std::size_t n = responses.size();
  const double window = kPi / 3.0;
  double best_norm = -1.0, best_x = 0.0, best_y = 0.0;
  double sum_x = 0.0, sum_y = 0.0;
  std::size_t end = 0;  // one past the last response in the window, index into the doubled list
  for (std::size_t start = 0; start < n; ++start) {
    if (end < start) end = start;
    while (end < start + n) {
      const Response& r = responses[end % n];
      const double angle = r.angle + (end >= n ? 2.0 * kPi : 0.0);
      if (angle - responses[start].angle >= window) break;
      sum_x += r.dx;
      sum_y += r.dy;
      ++end;
    }
    const double norm = sum_x * sum_x + sum_y * sum_y;
    if (norm > best_norm) {
      best_norm = norm;
      best_x = sum_x;
      best_y = sum_y;
    }
    sum_x -= responses[start].dx;
    sum_y -= responses[start].dy;
  }
  return std::atan2(best_y, best_x);
}

// 20 x 20 Gaussian weights (sigma 3.3 s) of the descriptor samples at ((k - 9.5) s, (l - 9.5) s).
const std::array<double, 400>& DescriptorWeights() {
  static const std::array<double, 400> weights = [] {
    std::array<double, 400> out{};
    for (int l = 0; l < 20; ++l) {
      for (int k = 0; k < 20; ++k) {
        const double u = k - 9.5, v = l - 9.5;
        out[l * 20 + k] = std::exp(-(u * u + v * v) / (2.0 * 3.3 * 3.3));
      }
    }
    return out;
  }();
  return weights;
}

// The 64-D (or 128-D) descriptor of the 20 s square turned by `angle` (radians).
void Describe(const Integral& in, const cv::KeyPoint& kp, double angle, bool extended, float* out) {
  const double s = 1.2 * kp.size / 9.0;
  const double haar = 2.0 * s;
  const double co = std::cos(angle), si = std::sin(angle);
  const int per_region = extended ? 8 : 4;
  double acc[128] = {};
  const std::array<double, 400>& weights = DescriptorWeights();
  for (int l = 0; l < 20; ++l) {
    const double v = (l - 9.5) * s;
    for (int k = 0; k < 20; ++k) {
      const double u = (k - 9.5) * s;
      // Sample position: the keypoint plus u along the dominant direction and v across it.
      double gx, gy;
      if (!Haar(in, kp.pt.x + u * co - v * si, kp.pt.y + u * si + v * co, haar, &gx, &gy)) {
        continue;
      }
      const double w = weights[l * 20 + k];
      // The gradient in the keypoint's frame.
      const double du = w * (co * gx + si * gy);
      const double dv = w * (-si * gx + co * gy);
      double* region = acc + ((l / 5) * 4 + k / 5) * per_region;
      if (!extended) {
        region[0] += du;
        region[1] += std::abs(du);
        region[2] += dv;
        region[3] += std::abs(dv);
      } else {
        // Sums of du split by the sign of dv, and of dv by the sign of du.
        const int a = dv < 0 ? 0 : 2;
        region[a] += du;
        region[a + 1] += std::abs(du);
        const int b = du < 0 ? 4 : 6;
        region[b] += dv;
        region[b + 1] += std::abs(dv);
      }
    }
  }
  const int dims = 16 * per_region;
  double norm = 0.0;
  for (int d = 0; d < dims; ++d) norm += acc[d] * acc[d];
  norm = std::sqrt(norm);
  const double scale = norm > 0.0 ? 1.0 / norm : 0.0;
  for (int d = 0; d < dims; ++d) out[d] = static_cast<float>(acc[d] * scale);
}

}  // namespace

void SurfOptions::Check() const {
  if (!std::isfinite(hessian_threshold) || hessian_threshold < 0.0) {
    Fail("hessian_threshold", Str(hessian_threshold), "must be finite and >= 0");
  }
  if (octaves < 1 || octaves > 10) Fail("octaves", Str(octaves), "must be in 1..10");
  if (intervals < 3 || intervals > 16) {
    Fail("intervals", Str(intervals), "must be in 3..16 (maxima need a scale above and below)");
  }
  if (init_sample < 1 || init_sample > 64) {
    Fail("init_sample", Str(init_sample), "must be in 1..64 px");
  }
  if (max_features < 0) Fail("max_features", Str(max_features), "must be >= 0 (0: all)");
}

void DetectAndComputeSurf(const cv::Mat& gray, const cv::Mat& mask, const SurfOptions& options,
                          std::vector<cv::KeyPoint>* keypoints, cv::Mat* descriptors) {
  options.Check();
  if (keypoints == nullptr || descriptors == nullptr) {
    throw Error("DetectAndComputeSurf: keypoints and descriptors must not be null");
  }
  if (gray.empty() || gray.type() != CV_8UC1) {
    throw Error("DetectAndComputeSurf: image must be a non-empty CV_8UC1, got type " + Str(gray.type()) + " size " +
                Str(gray.cols) + "x" + Str(gray.rows));
  }
  if (!mask.empty() && (mask.type() != CV_8UC1 || mask.size() != gray.size())) {
    throw Error("DetectAndComputeSurf: mask must be empty or CV_8UC1 " + Str(gray.cols) + "x" + Str(gray.rows) +
                ", got type " + Str(mask.type()) + " size " + Str(mask.cols) + "x" + Str(mask.rows));
  }
  keypoints->clear();
  const Integral in(gray);
  std::unique_ptr<Integral> mask_sum;
  if (!mask.empty()) {
    cv::Mat binary;
    cv::threshold(mask, binary, 0, 1, cv::THRESH_BINARY);  // 1 where mask != 0
    mask_sum = std::make_unique<Integral>(binary);
  }

  std::vector<Candidate> candidates;
  for (int o = 0; o < options.octaves; ++o) {
    const int step = options.init_sample << o;
    const int smallest = 3 * ((2 << o) + 1);
    if (smallest > std::min(gray.cols, gray.rows)) break;
    std::vector<Layer> layers;
    layers.reserve(options.intervals);
    for (int i = 0; i < options.intervals; ++i) {
      layers.push_back(ComputeLayer(in, 3 * ((2 << o) * (i + 1) + 1), step));
    }
    for (int i = 1; i + 1 < options.intervals; ++i) {
      FindMaxima(in, mask_sum.get(), layers[i - 1], layers[i], layers[i + 1], o, options.hessian_threshold,
                 &candidates);
    }
  }
  if (options.max_features > 0 && candidates.size() > static_cast<std::size_t>(options.max_features)) {
    std::stable_sort(candidates.begin(), candidates.end(),
                     [](const Candidate& a, const Candidate& b) { return a.keypoint.response > b.keypoint.response; });
    candidates.resize(options.max_features);
    std::sort(candidates.begin(), candidates.end(),
              [](const Candidate& a, const Candidate& b) { return a.order < b.order; });
  }

  const int dims = options.extended ? 128 : 64;
  descriptors->create(static_cast<int>(candidates.size()), dims, CV_32F);
  keypoints->reserve(candidates.size());
  for (std::size_t n = 0; n < candidates.size(); ++n) {
    cv::KeyPoint kp = candidates[n].keypoint;
    double angle = 0.0;
    if (!options.upright) {
      angle = DominantOrientation(in, kp);
      double degrees = angle * 180.0 / kPi;
      if (degrees < 0.0) degrees += 360.0;
      kp.angle = static_cast<float>(degrees);
      if (kp.angle >= 360.0f) kp.angle = 0.0f;  // rounding of 359.99999...
    }
    Describe(in, kp, angle, options.extended, descriptors->ptr<float>(static_cast<int>(n)));
    keypoints->push_back(kp);
  }
}

}  // namespace mdreg::eval
