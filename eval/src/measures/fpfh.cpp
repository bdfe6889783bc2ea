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
// PCL's own inputs, and the SPFH rows are numbered as PCL numbers them, so the descriptors are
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
    // PCL numbers the rows in that order, skipping a point without neighbours; its lookup stays 0.
    std::vector<pcl::Indices> neighbours(spfh.size());
    tbb::parallel_for(std::size_t(0), chunks(spfh.size()), [&](std::size_t c) {
      std::vector<float> d2;
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i)
        if (this->searchForNeighbors(*surface_, spfh[i], search_parameter_, neighbours[i], d2) == 0)
          neighbours[i].clear();
    });
    std::vector<int> lookup(surface_->size(), 0), row_of(spfh.size(), -1);
    int rows = 0;
    for (std::size_t i = 0; i < spfh.size(); ++i)
      if (!neighbours[i].empty()) {
        row_of[i] = rows;
        lookup[spfh[i]] = rows++;
      }
    tbb::parallel_for(std::size_t(0), chunks(spfh.size()), [&](std::size_t c) {
      for (std::size_t i = c * kChunk; i < std::min(spfh.size(), (c + 1) * kChunk); ++i)
        if (row_of[i] >= 0)
          computePointSPFHSignature(*surface_, *normals_, spfh[i], row_of[i], neighbours[i], hist_f1_, hist_f2_,
                                    hist_f3_);
    });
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
