// Brute-force L2 matching of 3D descriptors, and the MD3dR / MD3dUR input sets.
#include <Eigen/Core>
#include <algorithm>
#include <map>
#include <cmath>
#include <limits>
#include <set>
#include <utility>

#include "features3d/features3d_internal.hpp"
#include "mdreg/error.hpp"

namespace mdreg::eval {
namespace {

using MatrixRF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

double ExactDistance(const float* x, const float* y, int dims) {
  double s = 0;
  for (int j = 0; j < dims; ++j) {
    const double d = static_cast<double>(x[j]) - y[j];
    s += d * d;
  }
  return std::sqrt(s);
}

bool Before(const Correspondence& x, const Correspondence& y) {
  if (x.distance != y.distance) return x.distance < y.distance;
  if (x.a != y.a) return x.a < y.a;
  return x.b < y.b;
}

}  // namespace

std::vector<Correspondence> MatchFeatures3D(const Prepared3D& a, const Prepared3D& b, int measure_id,
                                            const Match3DOptions& options) {
  options.Check();
  const Descriptors3D* da = a.Find(measure_id);
  const Descriptors3D* db = b.Find(measure_id);
  if (!da || !db)
    throw Error("MatchFeatures3D: measure " + std::to_string(measure_id) + " was not prepared on " +
                (da ? "the sample side" : "the model side"));
  if (!da->error.empty()) throw Error("model side: " + da->error);
  if (!db->error.empty()) throw Error("sample side: " + db->error);
  const int dims = da->dims;
  if (db->dims != dims) throw Error("MatchFeatures3D: descriptor sizes differ");
  const int na = static_cast<int>(da->rows.size()), nb = static_cast<int>(db->rows.size());
  std::vector<Correspondence> out;
  if (na == 0 || nb == 0) return out;

  // Squared distances |x|^2 + |y|^2 - 2 x.y through one matrix product (single-threaded Eigen,
  // so the bits do not depend on the thread count); exact distances are recomputed for the
  // kept pairs.
  const Eigen::Map<const MatrixRF> A(da->data.data(), na, dims);
  const Eigen::Map<const MatrixRF> B(db->data.data(), nb, dims);
  const Eigen::VectorXf a2 = A.rowwise().squaredNorm();
  const Eigen::VectorXf b2 = B.rowwise().squaredNorm();
  MatrixRF D = -2.0f * (A * B.transpose());
  D.colwise() += a2;
  D.rowwise() += b2.transpose();

  const float inf = std::numeric_limits<float>::infinity();
  std::vector<int> best_b(na, -1), best_a(nb, -1);
  std::vector<float> d1(na, inf), d2(na, inf), col_best(nb, inf);
  for (int i = 0; i < na; ++i) {
    for (int j = 0; j < nb; ++j) {
      const float d = D(i, j);
      if (d < d1[i]) {
        d2[i] = d1[i];
        d1[i] = d;
        best_b[i] = j;
      } else if (d < d2[i]) {
        d2[i] = d;
      }
      if (d < col_best[j]) {
        col_best[j] = d;
        best_a[j] = i;
      }
    }
  }
  const double ratio2 = options.lowe_ratio * options.lowe_ratio;
  for (int i = 0; i < na; ++i) {
    const int j = best_b[i];
    if (j < 0) continue;
    if (options.reciprocal && best_a[j] != i) continue;
    if (options.lowe_ratio > 0 && nb > 1 && !(std::max(d1[i], 0.0f) < ratio2 * std::max(d2[i], 0.0f))) continue;
    Correspondence c;
    c.a = da->rows[i];
    c.b = db->rows[j];
    c.distance = static_cast<float>(ExactDistance(&da->data[static_cast<std::size_t>(i) * dims],
                                                  &db->data[static_cast<std::size_t>(j) * dims], dims));
    out.push_back(c);
  }
  std::sort(out.begin(), out.end(), Before);
  if (options.best_k > 0 && out.size() > options.best_k) out.resize(options.best_k);
  return out;
}

std::vector<Correspondence> Interleave3D(const std::vector<std::vector<Correspondence>>& sets) {
  std::vector<Correspondence> out;
  std::set<std::pair<int, int>> taken;
  std::size_t longest = 0;
  for (const auto& s : sets) longest = std::max(longest, s.size());
  for (std::size_t rank = 0; rank < longest; ++rank) {
    for (const auto& s : sets) {
      if (rank >= s.size()) continue;
      if (taken.insert({s[rank].a, s[rank].b}).second) out.push_back(s[rank]);
    }
  }
  return out;
}

std::vector<Correspondence> Intersect3D(const std::vector<Correspondence>& x, const std::vector<Correspondence>& y) {
  std::set<std::pair<int, int>> in_y;
  for (const auto& c : y) in_y.insert({c.a, c.b});
  std::set<std::pair<int, int>> taken;
  std::vector<Correspondence> out;
  for (const auto& c : x) {
    const std::pair<int, int> key{c.a, c.b};
    if (in_y.count(key) && taken.insert(key).second) out.push_back(c);
  }
  return out;
}

void UniquenessFilter3D(std::vector<std::vector<Correspondence>>* sets) {
  std::map<int, int> partner;  // model keypoint -> sample keypoint, -1 once two sets disagree
  for (const auto& set : *sets)
    for (const Correspondence& c : set) {
      auto [it, inserted] = partner.emplace(c.a, c.b);
      if (!inserted && it->second != c.b) it->second = -1;
    }
  for (auto& set : *sets)
    set.erase(std::remove_if(set.begin(), set.end(), [&](const Correspondence& c) { return partner[c.a] < 0; }),
              set.end());
}

}  // namespace mdreg::eval
