// Brute-force matching with cross-check, Lowe's ratio and best-K.
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <tuple>

#include "features2d/features2d.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {

void Match2DOptions::Check() const {
  if (!(lowe_ratio >= 0.0 && lowe_ratio <= 1.0)) {
    std::ostringstream msg;
    msg << "Match2DOptions.lowe_ratio = " << lowe_ratio << ": must be in [0, 1] (0: off)";
    throw Error(msg.str());
  }
}

std::vector<Correspondence> MatchFeatures2D(const Features2D& a, const Features2D& b, const Match2DOptions& options,
                                            std::vector<Correspondence>* mutual_all) {
  if (mutual_all) mutual_all->clear();
  options.Check();
  if (a.norm_type != b.norm_type) {
    throw Error("MatchFeatures2D: the two sides use different norms (" + std::to_string(a.norm_type) + " vs " +
                std::to_string(b.norm_type) + ")");
  }
  if (a.norm_type != cv::NORM_L2 && a.norm_type != cv::NORM_HAMMING) {
    throw Error("MatchFeatures2D: norm_type must be cv::NORM_L2 or cv::NORM_HAMMING (got " +
                std::to_string(a.norm_type) + ")");
  }
  const int na = a.descriptors.rows, nb = b.descriptors.rows;
  if (na != static_cast<int>(a.keypoints.size()) || nb != static_cast<int>(b.keypoints.size())) {
    throw Error("MatchFeatures2D: descriptor rows differ from the number of keypoints");
  }
  if (na == 0 || nb == 0) return {};
  if (a.descriptors.cols != b.descriptors.cols || a.descriptors.type() != b.descriptors.type()) {
    throw Error("MatchFeatures2D: descriptors differ in length or type (" + std::to_string(a.descriptors.cols) +
                " vs " + std::to_string(b.descriptors.cols) + ")");
  }
  // Full na x nb distance matrix; every element is computed independently of the work split.
  cv::Mat dist;
  cv::batchDistance(a.descriptors, b.descriptors, dist, -1, cv::noArray(), a.norm_type, 0, cv::noArray(), 0, false);
  if (dist.type() != CV_32F) dist.convertTo(dist, CV_32F);

  constexpr float kInf = std::numeric_limits<float>::infinity();
  std::vector<int> best_ab(na, -1), best_ba(nb, -1);
  std::vector<float> d1_ab(na, kInf), d2_ab(na, kInf), d1_ba(nb, kInf);
  for (int i = 0; i < na; ++i) {
    const float* row = dist.ptr<float>(i);
    for (int j = 0; j < nb; ++j) {
      const float d = row[j];
      if (d < d1_ab[i]) {  // strict: the lowest index wins ties
        d2_ab[i] = d1_ab[i];
        d1_ab[i] = d;
        best_ab[i] = j;
      } else if (d < d2_ab[i]) {
        d2_ab[i] = d;
      }
      if (d < d1_ba[j]) {
        d1_ba[j] = d;
        best_ba[j] = i;
      }
    }
  }
  std::vector<Correspondence> out;
  out.reserve(na);
  for (int i = 0; i < na; ++i) {
    const int j = best_ab[i];
    if (j < 0) continue;
    if (mutual_all && best_ba[j] == i) mutual_all->push_back({i, j, d1_ab[i]});
    if (options.cross_check && best_ba[j] != i) continue;
    if (options.lowe_ratio > 0 && !(d1_ab[i] < options.lowe_ratio * d2_ab[i])) continue;
    out.push_back({i, j, d1_ab[i]});
  }
  std::sort(out.begin(), out.end(), [](const Correspondence& p, const Correspondence& q) {
    return std::tie(p.distance, p.a, p.b) < std::tie(q.distance, q.a, q.b);
  });
  if (options.best_k > 0 && out.size() > options.best_k) out.resize(options.best_k);
  return out;
}

}  // namespace mdreg::eval
