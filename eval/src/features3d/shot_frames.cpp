#include "features3d/shot_frames.hpp"

#include <pcl/features/shot_lrf.h>

#include <map>
#include <memory>
#include <mutex>

namespace mdreg::eval {
namespace {

struct Entry {
  std::mutex mutex;  // held while the frames are computed: the other SHOT waits for them
  double radius_m = 0;
  ShotFrames3D::ConstPtr frames;
};

// The open scopes by cloud: a cloud is registered only while its scope lives, so an address
// reused by a later cloud never finds another's frames.
std::mutex g_mutex;
std::map<const ::mdreg::Cloud3D*, std::shared_ptr<Entry>> g_open;

ShotFrames3D::ConstPtr Compute(const PointCloud3D::ConstPtr& points, const pcl::IndicesConstPtr& indices,
                               double radius_m) {
  pcl::SHOTLocalReferenceFrameEstimation<Point3D, pcl::ReferenceFrame> lrf;
  lrf.setRadiusSearch(radius_m);
  lrf.setInputCloud(points);
  lrf.setIndices(indices);
  auto frames = std::make_shared<ShotFrames3D>();
  lrf.compute(*frames);
  return frames;
}

}  // namespace

ShotFramesScope::ShotFramesScope(const ::mdreg::Cloud3D& cloud) : cloud_(&cloud) {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_open[cloud_] = std::make_shared<Entry>();
}

ShotFramesScope::~ShotFramesScope() {
  std::lock_guard<std::mutex> lock(g_mutex);
  g_open.erase(cloud_);
}

ShotFrames3D::ConstPtr SharedShotFrames(const ::mdreg::Cloud3D& cloud, const PointCloud3D::ConstPtr& points,
                                        const pcl::IndicesConstPtr& indices, double radius_m) {
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard<std::mutex> lock(g_mutex);
    const auto it = g_open.find(&cloud);
    if (it != g_open.end()) entry = it->second;
  }
  if (!entry) return Compute(points, indices, radius_m);
  std::lock_guard<std::mutex> lock(entry->mutex);
  if (!entry->frames) {
    entry->frames = Compute(points, indices, radius_m);
    entry->radius_m = radius_m;
  }
  return entry->radius_m == radius_m ? entry->frames : Compute(points, indices, radius_m);
}

}  // namespace mdreg::eval
