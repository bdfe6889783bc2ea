// FPFH (Rusu et al. 2009), 33 bins: PCL's, with its options section features3d.fpfh (its radius).
#include <pcl/common/point_tests.h>
#include <pcl/features/fpfh.h>
#include <pcl/features/pfh_tools.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>

#include "eval_config.hpp"
#include "features3d/pair_features.hpp"
#include "measures/builtin.hpp"
#include "measures/pcl_describe.hpp"

namespace mdreg::eval {

// features3d.fpfh: FPFH's radius, from the scene's descriptor radius (the shared 3D preparation's).
struct FpfhOptions {
  // adaptive profile: radius = radius_factor * descriptor radius. FPFH combines the histograms of
  // the neighbours' neighbourhoods, so its support is twice its radius: 0.5 gives it SHOT's
  // support, at a quarter of the cost and with no loss of accuracy (measured, see the report).
  // report profile: the descriptor radius, as the 2014 run (the factor is not used).
  double radius_factor = 0.5;
  void Check() const {
    RequireOption(radius_factor > 0 && radius_factor <= 1, "features3d.fpfh.radius_factor", radius_factor,
                  "must be in (0, 1]");
  }
  template <class Self, class Visitor>  // each field once (options.hpp)
  static void VisitFields(Self& s, Visitor&& v) {
    v("radius_factor", s.radius_factor);
  }
};

namespace {

std::atomic<std::uint64_t> g_fpfh_pcl_spfh{0};

using PclFpfh = pcl::FPFHEstimation<pcl::PointXYZRGBA, pcl::Normal, pcl::FPFHSignature33>;

// Whether ComputePairFeatures gives pcl::computePairFeatures' bits with the PCL this process has
// loaded, on 4096 seeded pairs (1 in 8 with a shared coordinate), checked once: its exactness
// rests on PCL's build (SSE2 lanes, no fused multiply-add). A PCL built otherwise gets PCL's own
// SPFH pass (FpfhPclSpfhRuns counts it).
bool PairFeaturesMatchThisPcl() {
  static const bool match = [] {
    std::mt19937 rng(33);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    for (int k = 0; k < 4096; ++k) {
      const Eigen::Vector4f p1(u(rng), u(rng), 1.5f + u(rng), 1.0f);
      Eigen::Vector4f p2 = p1 + Eigen::Vector4f(0.02f * u(rng), 0.02f * u(rng), 0.02f * u(rng), 0.0f);
      if (k % 8 == 0) p2[k % 3] = p1[k % 3];
      Eigen::Vector4f n1(u(rng), u(rng), u(rng), 0.0f), n2(u(rng), u(rng), u(rng), 0.0f);
      n1.head<3>().normalize();
      n2.head<3>().normalize();
      float want[4];
      const bool full = pcl::computePairFeatures(p1, n1, p2, n2, want[0], want[1], want[2], want[3]);
      const PairFeatures got = ComputePairFeatures(p1, n1, p2, n2);
      const float have[4] = {got.f1, got.f2, got.f3, got.f4};
      if (got.full != full || std::memcmp(have, want, sizeof want) != 0) return false;
    }
    return true;
  }();
  return match;
}

// pcl::FPFHEstimation with its two passes in parallel, written here because PCL's FPFHEstimationOMP
// would start OpenMP threads beside the evaluator's TBB arena, and computes each pair's features
// twice (once for each point's SPFH): the SPFH of every neighbour of a keypoint, then each
// keypoint's weighted sum. Each pair's features are PCL's (ComputePairFeatures, checked against
// this process's PCL), each sum is PCL's own function on PCL's own inputs, and each keypoint reads
// the same SPFH values as in PCL, so the descriptors are PCL's bit for bit
// (tests/eval/features3d_test.cpp); chunks are fixed, never by thread count.
class ParallelFpfh final : public PclFpfh {
 private:
  static constexpr std::size_t kChunk = 256;
  static std::size_t Chunks(std::size_t n) { return (n + kChunk - 1) / kChunk; }

  // PCL's SPFH of every listed point, each with its own radius search (its computePointSPFHSignature).
  void PclSpfh(const std::vector<int>& spfh, std::vector<char>* has_spfh) {
    tbb::parallel_for(std::size_t(0), Chunks(spfh.size()), [&](std::size_t c) {
      pcl::Indices nn;
      std::vector<float> d2;
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i) {
        if (this->searchForNeighbors(*surface_, spfh[i], search_parameter_, nn, d2) == 0) continue;
        computePointSPFHSignature(*surface_, *normals_, spfh[i], static_cast<int>(i), nn, hist_f1_, hist_f2_, hist_f3_);
        (*has_spfh)[i] = 1;
      }
    });
  }

  // The bins of one pair's features, as computePointSPFHSignature maps them (f1 an angle in
  // [-pi, pi], f2 and f3 cosines), clamped to the histograms.
  std::array<int, 3> Bins(float f1, float f2, float f3) const {
    auto clamp = [](int h, int bins) { return std::min(std::max(h, 0), bins - 1); };
    return {clamp(static_cast<int>(std::floor(nr_bins_f1_ * ((f1 + M_PI) * d_pi_))), nr_bins_f1_),
            clamp(static_cast<int>(std::floor(nr_bins_f2_ * ((f2 + 1.0) * 0.5))), nr_bins_f2_),
            clamp(static_cast<int>(std::floor(nr_bins_f3_ * ((f3 + 1.0) * 0.5))), nr_bins_f3_)};
  }

  // The same SPFHs with each pair's features computed once for both of its points
  // (ComputePairFeatures, PCL's computePairFeatures bit for bit). computePairFeatures(q, p) equals
  // computePairFeatures(p, q) (the pair is put in the same order, the offset negated exactly)
  // unless the two normals make equal angles with the offset, when neither call swaps, or an
  // offset coordinate is zero (the negation's signed zero): then the reverse is computed too. Each
  // SPFH bin is a sum of one increment (100 / (neighbours - 1)), so the bins are counted, in any
  // order, and the increments added in PCL's way after. A chunk counts into its own rows only; a
  // pair's count for a row of another chunk is kept in the chunk's list and added after (atomic
  // counts took half of this function's time). Returns false, having written nothing, when the
  // radius search was not symmetric: the caller then runs PCL's.
  bool SharedPairSpfh(const std::vector<int>& spfh, std::vector<char>* has_spfh) {
    const int bins[3] = {nr_bins_f1_, nr_bins_f2_, nr_bins_f3_};
    const int width = bins[0] + bins[1] + bins[2];
    std::vector<int> row_of(surface_->size(), -1);
    for (std::size_t i = 0; i < spfh.size(); ++i) row_of[spfh[i]] = static_cast<int>(i);
    std::vector<std::uint32_t> counts(spfh.size() * width, 0);
    std::vector<std::uint32_t> pairs(spfh.size(), 0);  // pairs counted for each row
    std::vector<std::uint32_t> neighbours(spfh.size(), 0);
    struct Later {  // a pair's bins for a row of another chunk
      int row;
      std::array<int, 3> bins;
    };
    std::vector<std::vector<Later>> later(Chunks(spfh.size()));
    auto add = [&](int row, const std::array<int, 3>& b) {
      std::uint32_t* r = counts.data() + static_cast<std::size_t>(row) * width;
      ++r[b[0]];
      ++r[bins[0] + b[1]];
      ++r[bins[0] + bins[1] + b[2]];
      ++pairs[row];
    };
    tbb::parallel_for(std::size_t(0), Chunks(spfh.size()), [&](std::size_t c) {
      pcl::Indices nn;
      std::vector<float> d2;
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i) {
        const int p = spfh[i];
        if (this->searchForNeighbors(*surface_, p, search_parameter_, nn, d2) == 0) continue;
        neighbours[i] = static_cast<std::uint32_t>(nn.size());
        const auto P = (*surface_)[p].getVector4fMap();
        const auto Np = (*normals_)[p].getNormalVector4fMap();
        for (const pcl::index_t q : nn) {
          const int j = row_of[q];
          if (q == p || (j >= 0 && j < static_cast<int>(i))) continue;  // the earlier row counts it
          const auto Q = (*surface_)[q].getVector4fMap();
          const auto Nq = (*normals_)[q].getNormalVector4fMap();
          const PairFeatures f = ComputePairFeatures(P, Np, Q, Nq);
          add(static_cast<int>(i), Bins(f.f1, f.f2, f.f3));
          if (j < 0) continue;
          // Ties, unordered angles (a NaN normal, which Prepare3D drops today) and a zero offset
          // coordinate (its negation's sign) take the reverse pair's own computation.
          const bool same = f.ordered && P[0] != Q[0] && P[1] != Q[1] && P[2] != Q[2];
          const PairFeatures g = same ? f : ComputePairFeatures(Q, Nq, P, Np);
          const std::array<int, 3> b = Bins(g.f1, g.f2, g.f3);
          if (static_cast<std::size_t>(j) / kChunk == c)
            add(j, b);
          else
            later[c].push_back({j, b});
        }
      }
    });
    for (const std::vector<Later>& l : later)
      for (const Later& e : l) add(e.row, e.bins);
    for (std::size_t i = 0; i < spfh.size(); ++i)
      if (neighbours[i] > 0 && pairs[i] != neighbours[i] - 1) return false;  // not symmetric
    tbb::parallel_for(std::size_t(0), Chunks(spfh.size()), [&](std::size_t c) {
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i) {
        if (neighbours[i] == 0) continue;
        (*has_spfh)[i] = 1;
        const float increment = 100.0f / static_cast<float>(neighbours[i] - 1);
        const std::uint32_t* r = counts.data() + i * width;
        for (int b = 0; b < width; ++b) {
          float v = 0.0f;
          for (std::uint32_t k = r[b]; k > 0; --k) v += increment;
          if (b < bins[0])
            hist_f1_(i, b) = v;
          else if (b < bins[0] + bins[1])
            hist_f2_(i, b - bins[0]) = v;
          else
            hist_f3_(i, b - bins[0] - bins[1]) = v;
        }
      }
    });
    return true;
  }

 protected:
  void computeFeature(PointCloudOut& output) override {
    const std::size_t keypoints = indices_->size();
    auto chunks = [&](std::size_t n) { return Chunks(n); };
    // Neither the set of points needing an SPFH nor an SPFH depends on the neighbours' order
    // (each bin adds one increment per pair): unsorted searches until the weighted sums.
    const bool sorted = tree_->getSortedResults();
    tree_->setSortedResults(false);
    // The points that need an SPFH, ascending (PCL's std::set order).
    std::vector<int> spfh;
    if (surface_ != input_ || keypoints != surface_->size()) {
      std::vector<std::vector<int>> found(chunks(keypoints));
      tbb::parallel_for(std::size_t(0), found.size(), [&](std::size_t c) {
        pcl::Indices nn;
        std::vector<float> d2;
        for (std::size_t k = c * kChunk; k < std::min(keypoints, (c + 1) * kChunk); ++k)
          if (this->searchForNeighbors((*indices_)[k], search_parameter_, nn, d2) != 0)
            found[c].insert(found[c].end(), nn.begin(), nn.end());
        std::sort(found[c].begin(), found[c].end());
        found[c].erase(std::unique(found[c].begin(), found[c].end()), found[c].end());
      });
      for (const std::vector<int>& f : found) spfh.insert(spfh.end(), f.begin(), f.end());
      std::sort(spfh.begin(), spfh.end());
      spfh.erase(std::unique(spfh.begin(), spfh.end()), spfh.end());
    } else {
      spfh.resize(keypoints);
      for (std::size_t i = 0; i < keypoints; ++i) spfh[i] = static_cast<int>(i);
    }
    hist_f1_.setZero(spfh.size(), nr_bins_f1_);
    hist_f2_.setZero(spfh.size(), nr_bins_f2_);
    hist_f3_.setZero(spfh.size(), nr_bins_f3_);
    // Row i holds spfh[i]'s SPFH, computed where it is searched. PCL numbers only the points with
    // neighbours (a point always finds itself), and a point without any reads PCL's row 0: the
    // first point that has them. The rows differ, the values read are the same.
    std::vector<char> has_spfh(spfh.size(), 0);
    if (!PairFeaturesMatchThisPcl() || !SharedPairSpfh(spfh, &has_spfh)) {
      ++g_fpfh_pcl_spfh;
      hist_f1_.setZero(spfh.size(), nr_bins_f1_);
      hist_f2_.setZero(spfh.size(), nr_bins_f2_);
      hist_f3_.setZero(spfh.size(), nr_bins_f3_);
      PclSpfh(spfh, &has_spfh);
    }
    tree_->setSortedResults(sorted);
    const auto first = std::find(has_spfh.begin(), has_spfh.end(), 1);
    std::vector<int> lookup(surface_->size(), first == has_spfh.end() ? 0 : static_cast<int>(first - has_spfh.begin()));
    for (std::size_t i = 0; i < spfh.size(); ++i)
      if (has_spfh[i]) lookup[spfh[i]] = static_cast<int>(i);
    std::vector<char> described(keypoints, 1);
    tbb::parallel_for(std::size_t(0), chunks(keypoints), [&](std::size_t c) {
      pcl::Indices nn;
      std::vector<float> d2;
      Eigen::VectorXf histogram;
      for (std::size_t k = c * kChunk; k < std::min(keypoints, (c + 1) * kChunk); ++k) {
        const pcl::index_t p = (*indices_)[k];
        if ((!input_->is_dense && !pcl::isFinite((*input_)[p])) ||
            this->searchForNeighbors(p, search_parameter_, nn, d2) == 0) {
          std::fill_n(output[k].histogram, 33, std::numeric_limits<float>::quiet_NaN());
          described[k] = 0;
          continue;
        }
        for (auto& n : nn) n = lookup[n];
        weightPointSPFHSignature(hist_f1_, hist_f2_, hist_f3_, nn, d2, histogram);
        std::copy_n(histogram.data(), histogram.size(), output[k].histogram);
      }
    });
    output.is_dense = std::all_of(described.begin(), described.end(), [](char d) { return d != 0; });
  }
};

class Fpfh final : public Descriptor3D {
 public:
  explicit Fpfh(double radius_factor) : radius_factor_(radius_factor) {}
  Descriptors3DOut Compute(const Cloud3D& cloud) const override {
    ParallelFpfh est;
    return DescribeWithPcl<ParallelFpfh, pcl::FPFHSignature33, 33>(est, cloud,
                                                                   radius_factor_ * cloud.descriptor_radius_m);
  }

 private:
  double radius_factor_;
};

}  // namespace

std::shared_ptr<const OptionsSection> FpfhSection() { return OptionsSection::Of<FpfhOptions>("features3d.fpfh"); }

std::shared_ptr<const Descriptor3D> MakeFpfh(const EvalConfig& config) {
  // The report profile's radius is the descriptor radius itself (1.0 * r is r, bit for bit).
  const bool report = config.impl().features3d.profile == Profile3D::kReport;
  return std::make_shared<Fpfh>(report ? 1.0
                                       : config.impl().sections.at("features3d.fpfh").As<FpfhOptions>().radius_factor);
}

std::uint64_t FpfhPclSpfhRuns() { return g_fpfh_pcl_spfh.load(); }

}  // namespace mdreg::eval
