// Ray-cast renderer for the demo/test scene. Texture is procedural and attached to the surfaces
// (value noise over several scales plus random discs), so both snapshots see the same scene.
#include "mdreg/synth.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>

#include "mdreg/error.hpp"
#include "mdreg/version.hpp"

namespace mdreg {

void SynthOptions::Check() const {
  if (width < 16 || height < 16) throw Error("synth: width and height must be at least 16");
  if (!(min_depth_m > 0.3 && max_depth_m > min_depth_m + 0.3 && max_depth_m <= 10))
    throw Error("synth: depth range must satisfy 0.3 < min < max - 0.3 and max <= 10 m, got " +
                std::to_string(min_depth_m) + ":" + std::to_string(max_depth_m));
  if (boxes < 0 || boxes > 32) throw Error("synth: boxes must be in 0..32");
  if (!(invalid_fraction >= 0 && invalid_fraction < 0.5)) throw Error("synth: invalid_fraction must be in [0, 0.5)");
}

Json SynthOptions::ToJson() const {
  return Json{{"width", width},
              {"height", height},
              {"min_depth_m", min_depth_m},
              {"max_depth_m", max_depth_m},
              {"boxes", boxes},
              {"invalid_fraction", invalid_fraction},
              {"random_seed", random_seed}};
}

namespace {

std::uint32_t Hash(std::int64_t x, std::int64_t y, std::uint32_t salt) {
  std::uint64_t h = static_cast<std::uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
                    (static_cast<std::uint64_t>(y) + 0x632BE59BD9B4E019ull) * 0xC2B2AE3D27D4EB4Full ^ salt;
  h ^= h >> 31;
  h *= 0xD6E8FEB86659FD93ull;
  h ^= h >> 29;
  return static_cast<std::uint32_t>(h);
}
double Unit(std::uint32_t h) { return (h & 0xFFFFFF) / double(0xFFFFFF); }

double ValueNoise(double s, double t, double cell, std::uint32_t salt) {
  const double x = s / cell, y = t / cell;
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx), iy = static_cast<std::int64_t>(fy);
  double ax = x - fx, ay = y - fy;
  ax = ax * ax * (3 - 2 * ax);
  ay = ay * ay * (3 - 2 * ay);
  const double v00 = Unit(Hash(ix, iy, salt)), v10 = Unit(Hash(ix + 1, iy, salt));
  const double v01 = Unit(Hash(ix, iy + 1, salt)), v11 = Unit(Hash(ix + 1, iy + 1, salt));
  return (v00 * (1 - ax) + v10 * ax) * (1 - ay) + (v01 * (1 - ax) + v11 * ax) * ay;
}

// Colour of surface `id` at surface coordinates (s, t) in metres.
Eigen::Vector3d Texture(int id, double s, double t, std::uint32_t seed) {
  const std::uint32_t salt = seed * 7919u + static_cast<std::uint32_t>(id) * 104729u;
  Eigen::Vector3d base(Unit(Hash(id, 1, salt)), Unit(Hash(id, 2, salt)), Unit(Hash(id, 3, salt)));
  double n = 0.45 * ValueNoise(s, t, 0.25, salt) + 0.35 * ValueNoise(s, t, 0.07, salt + 1) +
             0.2 * ValueNoise(s, t, 0.025, salt + 2);
  Eigen::Vector3d c = (0.35 + 0.65 * n) * (0.4 * base + Eigen::Vector3d::Constant(0.6));
  // A disc of its own colour in some 0.12 m cells: sharp blobs and corners for the detectors.
  const double cell = 0.12;
  const auto cx = static_cast<std::int64_t>(std::floor(s / cell)), cy = static_cast<std::int64_t>(std::floor(t / cell));
  const std::uint32_t hc = Hash(cx, cy, salt + 3);
  if (Unit(hc) < 0.45) {
    const double px = (cx + 0.25 + 0.5 * Unit(Hash(cx, cy, salt + 4))) * cell;
    const double py = (cy + 0.25 + 0.5 * Unit(Hash(cx, cy, salt + 5))) * cell;
    const double radius = (0.12 + 0.2 * Unit(Hash(cx, cy, salt + 6))) * cell;
    if ((s - px) * (s - px) + (t - py) * (t - py) < radius * radius)
      c = Eigen::Vector3d(Unit(Hash(cx, cy, salt + 7)), Unit(Hash(cx, cy, salt + 8)), Unit(Hash(cx, cy, salt + 9)));
  }
  return c.cwiseMax(0.0).cwiseMin(1.0) * 255.0;
}

struct Box {
  Eigen::Vector3d centre, half;  // half extents in the box frame
  double yaw;                    // about the camera y axis
};

}  // namespace

SynthPair SynthesizeScene(const SynthOptions& o, const KinectNoiseOptions& noise) {
  o.Check();
  noise.Check();
  Intrinsics k;
  k.cx = (o.width - 1) / 2.0;
  k.cy = (o.height - 1) / 2.0;
  k.fx = k.fy = Intrinsics{}.fx * o.width / 640.0;  // the Kinect focal length, scaled to the width
  std::mt19937_64 rng(o.random_seed);
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double z_min = o.min_depth_m, z_max = o.max_depth_m, range = z_max - z_min;
  // The floor becomes visible in the bottom row at about the near depth.
  const double floor_y = z_min * k.cy / k.fy * 1.05;
  std::vector<Box> boxes;
  for (int i = 0; i < o.boxes; ++i) {
    Box b;
    const double z = z_min + range * (0.15 + 0.6 * uni(rng));
    const double size = 0.12 * z * (0.6 + 0.8 * uni(rng));
    b.half =
        Eigen::Vector3d(size * (0.6 + 0.6 * uni(rng)), size * (0.5 + 0.7 * uni(rng)), size * (0.6 + 0.6 * uni(rng)));
    const double half_fov_x = k.cx / k.fx;
    b.centre = Eigen::Vector3d((uni(rng) * 2 - 1) * 0.7 * half_fov_x * z, floor_y - b.half.y(), z);
    b.yaw = (uni(rng) - 0.5) * 1.2;
    boxes.push_back(b);
  }
  const double wall_tilt = (uni(rng) - 0.5) * 0.4;  // back wall turned about y

  Frame clean = Frame::Allocate(o.width, o.height, k);
  for (int v = 0; v < o.height; ++v) {
    for (int u = 0; u < o.width; ++u) {
      const Eigen::Vector3d d((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
      double best = 1e9;
      int id = -1;
      double s = 0, t = 0;
      // Back wall: n . p = z_max with n = (sin tilt, 0, cos tilt).
      const Eigen::Vector3d nw(std::sin(wall_tilt), 0, std::cos(wall_tilt));
      const double tw = z_max * std::cos(wall_tilt) / nw.dot(d);
      if (tw > 0 && tw < best) {
        best = tw;
        id = 0;
        const Eigen::Vector3d p = tw * d;
        s = p.x() * std::cos(wall_tilt) - p.z() * std::sin(wall_tilt);
        t = p.y();
      }
      if (d.y() > 1e-9) {  // floor y = floor_y
        const double tf = floor_y / d.y();
        if (tf < best) {
          const Eigen::Vector3d p = tf * d;
          best = tf;
          id = 1;
          s = p.x();
          t = p.z();
        }
      }
      for (std::size_t bi = 0; bi < boxes.size(); ++bi) {
        const Box& b = boxes[bi];
        const double c = std::cos(b.yaw), sn = std::sin(b.yaw);
        Eigen::Matrix3d r;  // box frame -> camera
        r << c, 0, sn, 0, 1, 0, -sn, 0, c;
        const Eigen::Vector3d o_box = r.transpose() * (-b.centre), d_box = r.transpose() * d;
        double t0 = -1e9, t1 = 1e9;
        int axis = -1;
        bool hit = true;
        for (int a = 0; a < 3 && hit; ++a) {
          if (std::abs(d_box[a]) < 1e-12) {
            hit = std::abs(o_box[a]) <= b.half[a];
            continue;
          }
          double ta = (-b.half[a] - o_box[a]) / d_box[a], tb = (b.half[a] - o_box[a]) / d_box[a];
          if (ta > tb) std::swap(ta, tb);
          if (ta > t0) {
            t0 = ta;
            axis = a;
          }
          t1 = std::min(t1, tb);
          hit = t0 <= t1;
        }
        if (hit && t0 > 0 && t0 < best && axis >= 0) {
          best = t0;
          id = 2 + static_cast<int>(bi) * 3 + axis;
          const Eigen::Vector3d q = o_box + t0 * d_box;
          s = q[(axis + 1) % 3];
          t = q[(axis + 2) % 3];
        }
      }
      if (id < 0 || best > 1e8) continue;
      const Eigen::Vector3d p = best * d;
      float* xyz = clean.Point(u, v);
      xyz[0] = static_cast<float>(p.x());
      xyz[1] = static_cast<float>(p.y());
      xyz[2] = static_cast<float>(p.z());
      const Eigen::Vector3d col = Texture(id, s, t, static_cast<std::uint32_t>(o.random_seed));
      for (int ch = 0; ch < 3; ++ch) clean.Color(u, v)[ch] = static_cast<std::uint8_t>(std::lround(col[ch]));
    }
  }
  // Invalid-depth blobs (no return: dark or specular material, out of range).
  double invalid_area = 0;
  const double target = o.invalid_fraction * clean.Pixels();
  while (invalid_area < target) {
    const double cu = uni(rng) * o.width, cv = uni(rng) * o.height;
    const double ru = (0.02 + 0.06 * uni(rng)) * o.width, rv = (0.02 + 0.06 * uni(rng)) * o.height;
    invalid_area += 3.14159 * ru * rv;
    for (int v = std::max(0, int(cv - rv)); v < std::min(o.height, int(cv + rv) + 1); ++v)
      for (int u = std::max(0, int(cu - ru)); u < std::min(o.width, int(cu + ru) + 1); ++u)
        if ((u - cu) * (u - cu) / (ru * ru) + (v - cv) * (v - cv) / (rv * rv) <= 1.0) {
          float* xyz = clean.Point(u, v);
          xyz[0] = xyz[1] = xyz[2] = kInvalidDepth;
        }
  }
  KinectNoiseOptions na = noise, nb = noise;
  na.random_seed = o.random_seed * 2 + 1;
  nb.random_seed = o.random_seed * 2 + 2;
  NoiseReport ra, rb;
  SynthPair pair;
  pair.a = SynthesizeKinectB(clean, na, &ra);
  pair.b = SynthesizeKinectB(clean, nb, &rb);
  pair.meta = Json{{"schema", kMetaSchema},
                   {"version", kMetaVersion},
                   {"backend", "synth"},
                   {"device", {{"name", "mdreg synthetic Kinect"}}},
                   {"software_version", kVersion},
                   {"intrinsics", IntrinsicsToJson(k)},
                   {"depth_unit_m", noise.quantisation_m},
                   {"synth", o.ToJson()},
                   {"noise_model", noise.ToJson()},
                   {"noise_a", {{"seed", na.random_seed}, {"report", ra.ToJson()}}},
                   {"noise_b", {{"seed", nb.random_seed}, {"report", rb.ToJson()}}},
                   {"static", true}};
  return pair;
}

}  // namespace mdreg
