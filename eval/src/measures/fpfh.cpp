// FPFH (Rusu et al. 2009), 33 bins: PCL's, with the scene's FPFH support radius.
#include <pcl/common/point_tests.h>
#include <pcl/features/fpfh.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <limits>

#include "measures/builtin.hpp"
#include "measures/pcl_describe.hpp"

namespace mdreg::eval {
namespace {

using PclFpfh = pcl::FPFHEstimation<pcl::PointXYZRGBA, pcl::Normal, pcl::FPFHSignature33>;

// pcl::FPFHEstimation with its two passes in parallel, written here because PCL's FPFHEstimationOMP
// would start OpenMP threads beside the evaluator's TBB arena: the SPFH of every neighbour of a
// keypoint, then each keypoint's weighted sum. Each SPFH and each sum is PCL's own function on
// PCL's own inputs, and each keypoint reads the same SPFH values as in PCL, so the descriptors are
// PCL's bit for bit (tests/eval/measures_test.cpp); chunks are fixed, never by thread count.
class ParallelFpfh final : public PclFpfh {
 protected:
  void computeFeature(PointCloudOut& output) override {
    constexpr std::size_t kChunk = 256;
    const std::size_t keypoints = indices_->size();
    auto chunks = [&](std::size_t n) { return (n + kChunk - 1) / kChunk; };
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
    tbb::parallel_for(std::size_t(0), chunks(spfh.size()), [&](std::size_t c) {
      pcl::Indices nn;
      std::vector<float> d2;
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i) {
        if (this->searchForNeighbors(*surface_, spfh[i], search_parameter_, nn, d2) == 0) continue;
        computePointSPFHSignature(*surface_, *normals_, spfh[i], static_cast<int>(i), nn, hist_f1_, hist_f2_, hist_f3_);
        has_spfh[i] = 1;
      }
    });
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
  Descriptors3DOut Compute(const Cloud3D& cloud) const override {
    ParallelFpfh est;
    return DescribeWithPcl<ParallelFpfh, pcl::FPFHSignature33, 33>(est, cloud, cloud.fpfh_radius_m);
  }
};

}  // namespace

std::shared_ptr<const Descriptor3D> MakeFpfh(const EvalConfig&) { return std::make_shared<Fpfh>(); }

}  // namespace mdreg::eval
