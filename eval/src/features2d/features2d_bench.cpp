// Accuracy and cost of the 2D measures on a Kinect frame against a noise-synthesised, rotated
// copy (exact ground truth): per descriptor and model, mean and max abs error over the rotations.
//   mdreg-features2d-bench PCD|--synthetic [--seeds N] [--threshold PX] [--method M]
//                          [--step DEG] [--max-rot DEG] [--refine N] [--clean] [--single-thread]
//   (VERBOSE=1: one line per sample and measure)
#include <time.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "features2d/features2d.hpp"
#include "measures/builtin.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"

using namespace mdreg;
using namespace mdreg::eval;

static double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

// --synthetic: the tests' textured image (blurred noise under random shapes), rotated with
// cv::warpAffine, no noise.
static cv::Mat TexturedImage(int width, int height, std::uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat noise(height, width, CV_8UC3);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat img;
  cv::GaussianBlur(noise, img, {0, 0}, 3.0);
  for (int i = 0; i < 150; ++i) {
    const cv::Point c(rng.uniform(0, width), rng.uniform(0, height));
    const cv::Scalar colour(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256));
    if (i % 2) {
      cv::ellipse(img, c, {rng.uniform(4, 40), rng.uniform(4, 40)}, rng.uniform(0, 180), 0, 360, colour, cv::FILLED,
                  cv::LINE_AA);
    } else {
      cv::rectangle(img, c, c + cv::Point(rng.uniform(4, 50), rng.uniform(4, 50)), colour, cv::FILLED, cv::LINE_AA);
    }
  }
  return img;
}

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s PCD [--seeds N] [--threshold PX] [--method M] [--step DEG]\n", argv[0]);
    return 2;
  }
  std::string pcd = argv[1];
  int seeds = 1;
  double threshold = 3.0, step = 5, max_rot = 60;
  std::string method = "ransac";
  bool clean = false;
  int refine = Ransac2DOptions().refine_iterations;
  for (int i = 2; i < argc; ++i) {
    std::string f = argv[i];
    if (f == "--seeds")
      seeds = std::atoi(argv[++i]);
    else if (f == "--threshold")
      threshold = std::atof(argv[++i]);
    else if (f == "--method")
      method = argv[++i];
    else if (f == "--step")
      step = std::atof(argv[++i]);
    else if (f == "--max-rot")
      max_rot = std::atof(argv[++i]);
    else if (f == "--clean")
      clean = true;
    else if (f == "--refine")
      refine = std::atoi(argv[++i]);
    else if (f == "--single-thread")
      cv::setNumThreads(1);  // then the CPU column is the whole cost
  }
  const bool synthetic = pcd == "--synthetic";
  const Frame a = synthetic ? Frame() : LoadPcd(pcd);
  const cv::Mat synth_a = synthetic ? TexturedImage(640, 480, 7) : cv::Mat();
  const Features2DOptions fopt;
  const Match2DOptions mopt;
  const std::vector<int> ids = {kSift, kSurf, kOrb, kBrisk};
  const char* names[] = {"SIFT", "SURF", "ORB", "BRISK"};
  std::vector<Features2D> fa;
  for (int id : ids) fa.push_back(ComputeFeatures2D(id, synthetic ? synth_a : RgbMat(a), cv::Mat(), fopt));

  const std::vector<std::string> models = {"homography", "similarity", "affine"};
  struct Acc {
    double sum = 0, max = 0;
    int n = 0, fail = 0;
    double seconds = 0, inl = 0;
  };
  std::map<std::string, Acc> acc;
  std::map<int, double> feat_seconds, feat_cpu;
  std::map<int, double> kp_count;
  int samples = 0;
  for (int seed = 1; seed <= seeds; ++seed) {
    KinectNoiseOptions nopt;
    nopt.random_seed = static_cast<std::uint64_t>(seed);
    const Frame b = clean || synthetic ? a : SynthesizeKinectB(a, nopt);
    for (double r = 0; r <= max_rot + 1e-9; r += step) {
      cv::Mat rgb, mask;
      if (synthetic) {
        const Intrinsics k;
        cv::warpAffine(synth_a, rgb, cv::getRotationMatrix2D(cv::Point2f(k.cx, k.cy), -r, 1.0), synth_a.size(),
                       cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
        mask = RotatedImageMask(k, 640, 480, r);
      } else {
        std::vector<std::uint8_t> m;
        const Frame s = RotateFrame(b, r, &m);
        mask = cv::Mat(s.height, s.width, CV_8UC1, m.data()).clone() * 255;
        rgb = RgbMat(s);
      }
      std::vector<Features2D> fb;
      for (std::size_t d = 0; d < ids.size(); ++d) {
        const double cpu0 = ThreadCpuSeconds();
        fb.push_back(ComputeFeatures2D(ids[d], rgb, mask, fopt));
        feat_cpu[ids[d]] += ThreadCpuSeconds() - cpu0;
        feat_seconds[ids[d]] += fb.back().seconds;
        kp_count[ids[d]] += fb.back().keypoints.size();
      }
      ++samples;
      for (const std::string& model : models) {
        Ransac2DOptions ropt;
        ropt.model = ParseEnum<Model2D>(model, "model");
        ropt.threshold_px = threshold;
        ropt.refine_iterations = refine;
        ropt.method = MethodFor(ropt.model, ParseEnum<Method2D>(method, "--method"));
        std::vector<const Features2D*> pa, pb;
        for (std::size_t d = 0; d <= ids.size(); ++d) {
          Estimate e;
          std::string key;
          if (d < ids.size()) {
            e = RunDescriptor2D(ids[d], fa[d], fb[d], mopt, ropt);
            key = std::string(names[d]) + "/" + model;
            pa.push_back(&fa[d]);
            pb.push_back(&fb[d]);
          } else {
            e = RunMd2dR(pa, pb, mopt, ropt);
            key = "MD2dR/" + model;
          }
          Acc& x = acc[key];
          x.seconds += e.seconds;
          if (!e.ok) {
            ++x.fail;
            continue;
          }
          if (model == "homography") {  // the same homography, read through its closest similarity
            Acc& y = acc[key + "-at-centroid"];
            const double err = std::abs(WrapDeg(e.details["rotation_at_centroid_deg"].get<double>() - r));
            y.sum += err, y.max = std::max(y.max, err), y.inl += e.inlier_rate, ++y.n, y.seconds += e.seconds;
          }
          const double err = std::abs(WrapDeg(e.rotation_deg - r));
          x.sum += err;
          x.max = std::max(x.max, err);
          x.inl += e.inlier_rate;
          ++x.n;
          if (std::getenv("VERBOSE"))
            std::printf("seed %d r %5.1f %-18s err %+.4f inl %zu/%zu\n", seed, r, key.c_str(),
                        WrapDeg(e.rotation_deg - r), e.inliers, e.correspondences);
        }
      }
    }
  }
  std::printf("samples %d, threshold %.2f px, method %s, similarity refine rounds %d%s\n", samples, threshold,
              method.c_str(), refine,
              clean       ? ", clean B = A"
              : synthetic ? ", synthetic"
                          : "");
  std::printf(
      "| measure | model | mean abs (deg) | max abs (deg) | failed | mean inlier rate | match+fit s "
      "|\n|---|---|---|---|---|---|---|\n");
  for (const auto& [key, x] : acc) {
    const auto slash = key.find('/');
    std::printf("| %s | %s | %.4f | %.4f | %d | %.3f | %.4f |\n", key.substr(0, slash).c_str(),
                key.substr(slash + 1).c_str(), x.n ? x.sum / x.n : NAN, x.max, x.fail, x.n ? x.inl / x.n : NAN,
                x.seconds / samples);
  }
  std::printf(
      "| descriptor | keypoints (sample, mean) | features wall s (sample, mean) | calling-thread CPU s "
      "|\n|---|---|---|---|\n");
  for (std::size_t d = 0; d < ids.size(); ++d)
    std::printf("| %s | %.0f | %.4f | %.4f |\n", names[d], kp_count[ids[d]] / samples, feat_seconds[ids[d]] / samples,
                feat_cpu[ids[d]] / samples);
  return 0;
}
