// A plugin that misbehaves on chosen calls, for tests/eval/plugin_isolation_test.sh: a 2D
// descriptor NAME (OpenCV's ORB) and a 3D descriptor NAME3D (each keypoint's normal and colour).
// Built once per misbehaviour (BAD_NAME, BAD_MODE: segv, abort, exit0, hang). Each call counts
// itself in $MDREG_BAD_PLUGIN_DIR/<descriptor>.calls (across worker processes: a crash restarts
// the worker) and misbehaves when its number is listed in $MDREG_BAD_PLUGIN_CALLS ("3,5" or
// "all"); without MDREG_BAD_PLUGIN_DIR it behaves.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>

#include "mdreg/descriptor.hpp"

namespace {

// This call's number for `name` (1, 2, ...), counted under a lock in the counter file.
int CountCall(const std::string& name) {
  const char* dir = std::getenv("MDREG_BAD_PLUGIN_DIR");
  if (!dir) return 0;
  const std::string path = std::string(dir) + "/" + name + ".calls";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT, 0644);
  if (fd < 0) return 0;
  ::flock(fd, LOCK_EX);
  char buf[32] = {0};
  const ssize_t n = ::pread(fd, buf, sizeof buf - 1, 0);
  const int call = (n > 0 ? std::atoi(buf) : 0) + 1;
  const std::string text = std::to_string(call);
  if (::ftruncate(fd, 0) != 0 || ::pwrite(fd, text.data(), text.size(), 0) < 0) std::perror("bad plugin: counter");
  ::flock(fd, LOCK_UN);
  ::close(fd);
  return call;
}

bool Chosen(int call) {
  const char* list = std::getenv("MDREG_BAD_PLUGIN_CALLS");
  if (!list || call == 0) return false;
  if (std::string(list) == "all") return true;
  std::stringstream s(list);
  std::string item;
  while (std::getline(s, item, ','))
    if (std::atoi(item.c_str()) == call) return true;
  return false;
}

void MaybeMisbehave(const std::string& name) {
  if (!Chosen(CountCall(name))) return;
  const std::string mode = BAD_MODE;
  if (mode == "segv") std::raise(SIGSEGV);
  if (mode == "abort") std::abort();
  if (mode == "exit0") std::exit(0);
  if (mode == "hang") {
    std::signal(SIGTERM, SIG_IGN);  // only SIGKILL ends it
    for (;;) ::pause();
  }
}

class Orb2D final : public mdreg::Descriptor2D {
 public:
  mdreg::Features2DOut Compute(const mdreg::Image2D& image) const override {
    MaybeMisbehave(BAD_NAME);
    const cv::Mat rgb(image.height, image.width, CV_8UC3, const_cast<std::uint8_t*>(image.rgb));
    cv::Mat gray, mask;
    cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
    if (image.mask) mask = cv::Mat(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.mask));
    std::vector<cv::KeyPoint> kps;
    cv::Mat desc;
    cv::ORB::create(800)->detectAndCompute(gray, mask, kps, desc);
    mdreg::Features2DOut out;
    out.norm = mdreg::DescriptorNorm::kHamming;
    out.dims = desc.empty() ? 0 : desc.cols;
    for (std::size_t i = 0; i < kps.size(); ++i) {
      const cv::KeyPoint& k = kps[i];
      out.keypoints.push_back({k.pt.x, k.pt.y, k.size, k.angle, k.response, k.octave, k.class_id});
      out.u8.insert(out.u8.end(), desc.ptr<std::uint8_t>(static_cast<int>(i)),
                    desc.ptr<std::uint8_t>(static_cast<int>(i)) + desc.cols);
    }
    return out;
  }
};

class NormalColour3D final : public mdreg::Descriptor3D {
 public:
  mdreg::Descriptors3DOut Compute(const mdreg::Cloud3D& cloud) const override {
    MaybeMisbehave(std::string(BAD_NAME) + "3D");
    mdreg::Descriptors3DOut out;
    out.dims = 6;
    for (std::size_t k = 0; k < cloud.keypoints; ++k) {
      const std::size_t i = static_cast<std::size_t>(cloud.keypoint_indices[k]);
      for (int j = 0; j < 3; ++j) out.data.push_back(cloud.normals[3 * i + j]);
      for (int j = 0; j < 3; ++j) out.data.push_back(cloud.rgb[3 * i + j] / 255.0f);
    }
    return out;
  }
};

}  // namespace

MDREG_DESCRIPTOR_PLUGIN(registrar) {
  registrar.Add2D(BAD_NAME, std::make_shared<Orb2D>());
  registrar.Add3D(std::string(BAD_NAME) + "3D", std::make_shared<NormalColour3D>());
}
