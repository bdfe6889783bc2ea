// View samples: pose grid, naming, and the z-buffered mesh rendering (rule in dataset/SCHEMA.md).
// The rasteriser is written by hand: PCL and OpenCV offer no z-buffered forward projection that
// keeps, per pixel, the exact source point (their renderers interpolate), and ours is ~60 lines.
#include "mdreg/view.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <set>

#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"

namespace mdreg {

namespace {

constexpr double kPi = 3.14159265358979323846;
double Rad(double deg) { return deg * kPi / 180.0; }

// The nearest grid value; -0 becomes 0 so that names never read "-00.0".
double OnGrid(double v, double step) {
  const double r = std::round(v / step) * step;
  return r == 0 ? 0.0 : r;
}
bool IsOnGrid(double v, double step) { return std::abs(v / step - std::round(v / step)) < 1e-6; }

double ParseNumber(const std::string& text, const std::string& where) {
  double v = 0;
  const char* end = text.data() + text.size();
  const auto r = std::from_chars(text.data(), end, v);
  if (text.empty() || r.ec != std::errc() || r.ptr != end || !std::isfinite(v))
    throw Error(where + ": '" + text + "' is not a finite number");
  return v;
}

std::vector<std::string> Split(const std::string& text, char sep) {
  std::vector<std::string> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t at = text.find(sep, start);
    out.push_back(text.substr(start, at == std::string::npos ? std::string::npos : at - start));
    if (at == std::string::npos) return out;
    start = at + 1;
  }
}

std::string PoseText(const ViewPose& p) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "yaw %g, pitch %g, roll %g deg, t (%g, %g, %g) m", p.yaw_deg, p.pitch_deg, p.roll_deg,
                p.tx_m, p.ty_m, p.tz_m);
  return buf;
}

ViewPose Snapped(ViewPose p) {
  for (double* a : {&p.yaw_deg, &p.pitch_deg, &p.roll_deg}) *a = OnGrid(*a, kViewAngleStepDeg);
  for (double* t : {&p.tx_m, &p.ty_m, &p.tz_m}) *t = OnGrid(*t, kViewTranslationStepM);
  return p;
}

}  // namespace

bool ViewPose::operator==(const ViewPose& o) const { return ViewSampleName(*this) == ViewSampleName(o); }

std::string ViewSampleName(const ViewPose& pose) {
  const ViewPose p = Snapped(pose);
  char buf[128];
  std::snprintf(buf, sizeof buf, "view_y%+05.1f_p%+05.1f_r%+05.1f_tx%+.3f_ty%+.3f_tz%+.3f", p.yaw_deg, p.pitch_deg,
                p.roll_deg, p.tx_m, p.ty_m, p.tz_m);
  return buf;
}

void CheckViewPose(const ViewPose& p, const std::string& where) {
  const double angles[] = {p.yaw_deg, p.pitch_deg, p.roll_deg};
  const char* angle_names[] = {"yaw", "pitch", "roll"};
  for (int i = 0; i < 3; ++i) {
    const double limit = i == 2 ? 180 : 90;
    if (!std::isfinite(angles[i]) || std::abs(angles[i]) > limit)
      throw Error(where + ": " + angle_names[i] + " " + std::to_string(angles[i]) + " deg is outside [-" +
                  std::to_string(static_cast<int>(limit)) + ", " + std::to_string(static_cast<int>(limit)) + "]");
    if (!IsOnGrid(angles[i], kViewAngleStepDeg))
      throw Error(where + ": " + angle_names[i] + " " + std::to_string(angles[i]) +
                  " deg is not a multiple of 0.1 deg (the sample name's resolution)");
  }
  const double ts[] = {p.tx_m, p.ty_m, p.tz_m};
  const char* t_names[] = {"tx", "ty", "tz"};
  for (int i = 0; i < 3; ++i) {
    if (!std::isfinite(ts[i]) || std::abs(ts[i]) > 10)
      throw Error(where + ": " + t_names[i] + " " + std::to_string(ts[i]) + " m is outside [-10, 10]");
    if (!IsOnGrid(ts[i], kViewTranslationStepM))
      throw Error(where + ": " + t_names[i] + " " + std::to_string(ts[i]) +
                  " m is not a multiple of 1 mm (the sample name's resolution)");
  }
}

ViewPose ParseViewPose(const std::string& text) {
  const std::vector<std::string> parts = Split(text, ',');
  const std::string where = "--pose '" + text + "'";
  if (parts.size() != 6) throw Error(where + ": expected yaw,pitch,roll,tx,ty,tz (deg, deg, deg, m, m, m)");
  ViewPose p;
  double* fields[] = {&p.yaw_deg, &p.pitch_deg, &p.roll_deg, &p.tx_m, &p.ty_m, &p.tz_m};
  for (int i = 0; i < 6; ++i) *fields[i] = ParseNumber(parts[i], where);
  CheckViewPose(p, where);
  return Snapped(p);
}

std::vector<double> ParseValueList(const std::string& text, const std::string& flag) {
  std::vector<double> out;
  const std::string where = flag + " '" + text + "'";
  for (const std::string& item : Split(text, ',')) {
    const std::vector<std::string> range = Split(item, ':');
    if (range.size() == 1) {
      if (out.size() >= kMaxViewPoses)
        throw Error(where + ": more than " + std::to_string(kMaxViewPoses) + " values (the most poses a run makes)");
      out.push_back(ParseNumber(item, where));
    } else if (range.size() == 3) {
      const double lo = ParseNumber(range[0], where), hi = ParseNumber(range[1], where),
                   step = ParseNumber(range[2], where);
      if (!(step > 0) || hi < lo) throw Error(where + ": range '" + item + "' needs MIN <= MAX and STEP > 0");
      const double n = std::floor((hi - lo) / step + 1e-9);
      if (!(n < static_cast<double>(kMaxViewPoses - out.size())))
        throw Error(where + ": more than " + std::to_string(kMaxViewPoses) + " values (the most poses a run makes)");
      for (long i = 0; i <= static_cast<long>(n); ++i) out.push_back(lo + i * step);
    } else {
      throw Error(where + ": item '" + item + "' is neither a number nor MIN:MAX:STEP");
    }
  }
  return out;
}

Eigen::Matrix3d ViewRotation(const ViewPose& p) {
  using Eigen::AngleAxisd;
  using Eigen::Vector3d;
  return (AngleAxisd(Rad(p.yaw_deg), Vector3d::UnitY()) * AngleAxisd(Rad(p.pitch_deg), Vector3d::UnitX()) *
          AngleAxisd(Rad(p.roll_deg), Vector3d::UnitZ()))
      .toRotationMatrix();
}

Eigen::Matrix4d ViewTransform(const ViewPose& p, double pivot_z_m) {
  const Eigen::Matrix3d r = ViewRotation(p);
  const Eigen::Vector3d c(0, 0, pivot_z_m), t(p.tx_m, p.ty_m, p.tz_m);
  Eigen::Matrix4d out = Eigen::Matrix4d::Identity();
  out.topLeftCorner<3, 3>() = r;
  out.topRightCorner<3, 1>() = c + t - r * c;
  return out;
}

double MedianDepth(const Frame& f) {
  std::vector<float> z;
  z.reserve(f.Pixels());
  for (std::size_t i = 0; i < f.Pixels(); ++i)
    if (f.IsValid(i)) z.push_back(f.xyz[3 * i + 2]);
  if (z.empty()) throw Error("MedianDepth: the frame has no valid point");
  std::nth_element(z.begin(), z.begin() + z.size() / 2, z.end());
  return z[z.size() / 2];
}

std::size_t ViewPosesOptions::Count() const {
  const std::vector<double>* lists[] = {&yaw_deg, &pitch_deg, &roll_deg, &tx_m, &ty_m, &tz_m};
  std::size_t grid = 0;
  for (const auto* l : lists) {
    if (l->empty()) continue;
    grid = std::max<std::size_t>(grid, 1);
    if (grid > (kMaxViewPoses + 1) / l->size()) return kMaxViewPoses + 1;  // saturated: no overflow
    grid *= l->size();
  }
  return grid + std::min(poses.size(), kMaxViewPoses + 1) +
         std::min(static_cast<std::size_t>(std::max(random_count, 0)), kMaxViewPoses + 1);
}

void ViewPosesOptions::Check() const {
  if (random_count < 0) throw Error("--random must be >= 0");
  if (Count() > kMaxViewPoses)
    throw Error("view: more than " + std::to_string(kMaxViewPoses) +
                " poses asked for (the grid's product, --pose and --random together), the most one run makes; "
                "split the work into several runs");
  if (random_count > 0) {
    if (!(std::isfinite(max_angle_deg) && max_angle_deg >= 0 && max_angle_deg <= 90))
      throw Error("--max-angle must be within [0, 90] deg");
    if (!(std::isfinite(max_translation_m) && max_translation_m >= 0 && max_translation_m <= 10))
      throw Error("--max-translation must be within [0, 10] m");
  }
}

std::vector<PlannedPose> PlanViewPoses(const ViewPosesOptions& o) {
  o.Check();  // the count first: nothing below allocates more than kMaxViewPoses poses
  std::vector<PlannedPose> out;
  out.reserve(o.Count());
  std::set<std::string> names;
  auto add = [&](const ViewPose& p, const std::string& source, const std::string& where) {
    CheckViewPose(p, where);
    const ViewPose s = Snapped(p);
    if (!names.insert(ViewSampleName(s)).second) throw Error(where + ": pose " + ViewSampleName(s) + " is given twice");
    out.push_back({s, source});
  };
  const std::vector<double>* lists[] = {&o.yaw_deg, &o.pitch_deg, &o.roll_deg, &o.tx_m, &o.ty_m, &o.tz_m};
  const bool any_list = std::any_of(std::begin(lists), std::end(lists), [](auto* l) { return !l->empty(); });
  if (any_list) {
    std::vector<double> v[6];
    for (int i = 0; i < 6; ++i) v[i] = lists[i]->empty() ? std::vector<double>{0.0} : *lists[i];
    for (double yaw : v[0])
      for (double pitch : v[1])
        for (double roll : v[2])
          for (double tx : v[3])
            for (double ty : v[4])
              for (double tz : v[5]) {
                // Ranges accumulate rounding (0.1 * 3 != 0.3); the grid value is what was meant.
                ViewPose p{OnGrid(yaw, kViewAngleStepDeg / 1000),    OnGrid(pitch, kViewAngleStepDeg / 1000),
                           OnGrid(roll, kViewAngleStepDeg / 1000),   OnGrid(tx, kViewTranslationStepM / 1000),
                           OnGrid(ty, kViewTranslationStepM / 1000), OnGrid(tz, kViewTranslationStepM / 1000)};
                add(p, "grid", "grid pose (" + PoseText(p) + ")");
              }
  }
  for (const ViewPose& p : o.poses) add(p, "pose", "--pose (" + PoseText(p) + ")");
  if (o.random_count > 0) {
    // Each component uniform in [-max, max], snapped to the name grid, kept if the rotation's
    // magnitude and |t| are within the limits and the pose is new (rejection sampling).
    std::mt19937_64 rng(o.random_seed);
    std::uniform_real_distribution<double> angle(-o.max_angle_deg, o.max_angle_deg),
        trans(-o.max_translation_m, o.max_translation_m);
    int made = 0;
    for (long attempt = 0; made < o.random_count; ++attempt) {
      if (attempt > 0 && attempt % kViewPlanPollAttempts == 0 && o.keep_going && !o.keep_going()) return {};
      if (attempt > 1000L * o.random_count + 1000)
        throw Error("--random " + std::to_string(o.random_count) +
                    ": cannot draw that many distinct poses within --max-angle " + std::to_string(o.max_angle_deg) +
                    " and --max-translation " + std::to_string(o.max_translation_m));
      ViewPose p;
      p.yaw_deg = angle(rng);
      p.pitch_deg = angle(rng);
      p.roll_deg = angle(rng);
      p.tx_m = trans(rng);
      p.ty_m = trans(rng);
      p.tz_m = trans(rng);
      p = Snapped(p);
      Eigen::Matrix4d t = ViewTransform(p, 0);
      if (RotationMagnitudeDeg(t) > o.max_angle_deg + 1e-9) continue;
      if (Eigen::Vector3d(p.tx_m, p.ty_m, p.tz_m).norm() > o.max_translation_m + 1e-9) continue;
      if (names.count(ViewSampleName(p))) continue;
      add(p, "random", "random pose");
      out.back().random_seed = o.random_seed;
      ++made;
    }
  }
  if (out.empty()) throw Error("view: no pose given (use --yaw/--pitch/--roll/--tx/--ty/--tz, --pose or --random)");
  return out;
}

void RenderViewOptions::Check() const {
  if (!(std::isfinite(max_edge_jump) && max_edge_jump > 0)) throw Error("render option max_edge_jump must be > 0");
  if (!(std::isfinite(near_m) && near_m > 0)) throw Error("render option near_m must be > 0");
  if (!(std::isfinite(max_triangle_px) && max_triangle_px >= 1.5))
    throw Error("render option max_triangle_px must be >= 1.5 (a diagonal of the identity view is 1.41 px)");
}

RenderedView RenderView(const Frame& src, const Eigen::Matrix4d& T, const RenderViewOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  o.Check();
  src.Check("RenderView input");
  const Intrinsics& k = src.intrinsics;
  const int w = src.width, h = src.height;
  const std::size_t n = src.Pixels();
  // Each source point moved and projected; in[i] when drawable (valid and beyond the near plane).
  std::vector<Eigen::Vector3d> q(n);
  std::vector<double> pu(n), pv(n);
  std::vector<char> in(n, 0);
  const Eigen::Matrix3d r = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  for (std::size_t i = 0; i < n; ++i) {
    if (!src.IsValid(i)) continue;
    q[i] = r * Eigen::Vector3d(src.xyz[3 * i], src.xyz[3 * i + 1], src.xyz[3 * i + 2]) + t;
    if (!(q[i].z() > o.near_m)) continue;
    pu[i] = k.fx * q[i].x() / q[i].z() + k.cx;
    pv[i] = k.fy * q[i].y() / q[i].z() + k.cy;
    in[i] = 1;
  }
  RenderedView out;
  out.frame = Frame::Allocate(w, h, k);
  out.image_mask.assign(n, 0);
  out.depth.assign(n, std::numeric_limits<float>::infinity());
  out.source.assign(n, -1);
  std::vector<double> zbuf(n, std::numeric_limits<double>::infinity());
  auto connected = [&](std::size_t a, std::size_t b) {
    const double za = src.xyz[3 * a + 2], zb = src.xyz[3 * b + 2];
    return std::abs(za - zb) <= o.max_edge_jump * std::min(za, zb);
  };
  auto write = [&](std::size_t pixel, double z, std::size_t from) {
    if (!(z < zbuf[pixel])) return;  // strict: the first drawn keeps a tie, in a fixed order
    zbuf[pixel] = z;
    out.source[pixel] = static_cast<std::int32_t>(from);
  };
  std::vector<char> in_triangle(n, 0), drawn_vertex(n, 0);
  // One triangle (a, b, c) in source order; its screen-space area is positive when front-facing.
  auto draw = [&](std::size_t a, std::size_t b, std::size_t c) {
    in_triangle[a] = in_triangle[b] = in_triangle[c] = 1;
    if (!in[a] || !in[b] || !in[c]) return;
    const double ax = pu[a], ay = pv[a], bx = pu[b], by = pv[b], cx = pu[c], cy = pv[c];
    const double area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if (!(area > 1e-12)) return;  // back-facing or degenerate: that side of the surface was never seen
    const double l2 = o.max_triangle_px * o.max_triangle_px;
    if ((bx - ax) * (bx - ax) + (by - ay) * (by - ay) > l2 || (cx - bx) * (cx - bx) + (cy - by) * (cy - by) > l2 ||
        (ax - cx) * (ax - cx) + (ay - cy) * (ay - cy) > l2)
      return;
    // Front-facing and in view: its vertices are part of the drawn surface even when the
    // triangle covers no pixel centre.
    ++out.triangles;
    drawn_vertex[a] = drawn_vertex[b] = drawn_vertex[c] = 1;
    const int u0 = std::max(0, static_cast<int>(std::ceil(std::min({ax, bx, cx}) - 1e-9)));
    const int u1 = std::min(w - 1, static_cast<int>(std::floor(std::max({ax, bx, cx}) + 1e-9)));
    const int v0 = std::max(0, static_cast<int>(std::ceil(std::min({ay, by, cy}) - 1e-9)));
    const int v1 = std::min(h - 1, static_cast<int>(std::floor(std::max({ay, by, cy}) + 1e-9)));
    if (u0 > u1 || v0 > v1) return;

    const double iza = 1 / q[a].z(), izb = 1 / q[b].z(), izc = 1 / q[c].z();
    const double eps = -1e-9;  // inclusive edges: a centre on a shared edge is drawn by both
    for (int v = v0; v <= v1; ++v)
      for (int u = u0; u <= u1; ++u) {
        const double wa = ((bx - u) * (cy - v) - (by - v) * (cx - u)) / area;
        const double wb = ((cx - u) * (ay - v) - (cy - v) * (ax - u)) / area;
        const double wc = 1 - wa - wb;
        if (wa < eps || wb < eps || wc < eps) continue;
        const double z = 1 / (wa * iza + wb * izb + wc * izc);  // 1/z is linear in screen space
        // The vertex nearest the pixel centre (ties: a, b, c): within max_triangle_px / sqrt(3).
        const double da = (ax - u) * (ax - u) + (ay - v) * (ay - v), db = (bx - u) * (bx - u) + (by - v) * (by - v),
                     dc = (cx - u) * (cx - u) + (cy - v) * (cy - v);
        const std::size_t from = da <= db && da <= dc ? a : (db <= dc ? b : c);
        write(static_cast<std::size_t>(v) * w + u, z, from);
      }
  };
  for (int v = 0; v + 1 < h; ++v)
    for (int u = 0; u + 1 < w; ++u) {
      const std::size_t i00 = src.Index(u, v), i10 = i00 + 1, i01 = i00 + w, i11 = i01 + 1;
      const bool v00 = src.IsValid(i00), v10 = src.IsValid(i10), v01 = src.IsValid(i01), v11 = src.IsValid(i11);
      auto ok = [&](bool va, bool vb, bool vc, std::size_t a, std::size_t b, std::size_t c) {
        return va && vb && vc && connected(a, b) && connected(b, c) && connected(a, c);
      };
      // The two splits of the block: along 00-11 or along 10-01. Take the one with more
      // one-surface triangles, on a tie the shorter diagonal in depth.
      const bool d1a = ok(v00, v10, v11, i00, i10, i11), d1b = ok(v00, v11, v01, i00, i11, i01);
      const bool d2a = ok(v00, v10, v01, i00, i10, i01), d2b = ok(v10, v11, v01, i10, i11, i01);
      const int n1 = d1a + d1b, n2 = d2a + d2b;
      bool split1 = n1 > n2;
      if (n1 == n2 && n1 > 0) {
        const double diag1 = v00 && v11 ? std::abs(src.xyz[3 * i00 + 2] - src.xyz[3 * i11 + 2]) : 1e30;
        const double diag2 = v10 && v01 ? std::abs(src.xyz[3 * i10 + 2] - src.xyz[3 * i01 + 2]) : 1e30;
        split1 = diag1 < diag2;
      }
      // Vertex order keeps the source's orientation (u right, v down) in both splits.
      if (split1) {
        if (d1a) draw(i00, i10, i11);
        if (d1b) draw(i00, i11, i01);
      } else {
        if (d2a) draw(i00, i10, i01);
        if (d2b) draw(i10, i11, i01);
      }
    }
  // Every point of a drawn triangle, and every point in no triangle, also covers its nearest pixel:
  // a vertex on the rim of the mesh may sit just outside the triangles around its pixel centre.
  for (std::size_t i = 0; i < n; ++i) {
    if (!in[i] || (in_triangle[i] && !drawn_vertex[i])) continue;
    if (!in_triangle[i]) ++out.isolated_points;
    const long u = std::lround(pu[i]), v = std::lround(pv[i]);
    if (u < 0 || v < 0 || u >= w || v >= h) continue;
    write(static_cast<std::size_t>(v) * w + u, q[i].z(), i);
  }
  for (std::size_t p = 0; p < n; ++p) {
    if (out.source[p] < 0) continue;
    const std::size_t i = static_cast<std::size_t>(out.source[p]);
    out.image_mask[p] = 1;
    out.depth[p] = static_cast<float>(zbuf[p]);
    for (int c = 0; c < 3; ++c) {
      out.frame.xyz[3 * p + c] = static_cast<float>(q[i][c]);
      out.frame.rgb[3 * p + c] = src.rgb[3 * i + c];
    }
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

double ViewOverlap(const Frame& a, const Eigen::Matrix4d& T, const RenderedView& view, const RenderViewOptions& o) {
  const Intrinsics& k = view.frame.intrinsics;
  const int w = view.frame.width, h = view.frame.height;
  const Eigen::Matrix3d r = T.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T.topRightCorner<3, 1>();
  std::size_t valid = 0, seen = 0;
  for (std::size_t i = 0; i < a.Pixels(); ++i) {
    if (!a.IsValid(i)) continue;
    ++valid;
    const Eigen::Vector3d q = r * Eigen::Vector3d(a.xyz[3 * i], a.xyz[3 * i + 1], a.xyz[3 * i + 2]) + t;
    if (!(q.z() > o.near_m)) continue;
    const long u = std::lround(k.fx * q.x() / q.z() + k.cx), v = std::lround(k.fy * q.y() / q.z() + k.cy);
    if (u < 0 || v < 0 || u >= w || v >= h) continue;
    const double d = view.depth[static_cast<std::size_t>(v) * w + u];
    if (std::isfinite(d) && std::abs(q.z() - d) <= o.max_edge_jump * d) ++seen;
  }
  return valid ? static_cast<double>(seen) / valid : 0.0;
}

std::uint64_t SeedFor(std::uint64_t base, const std::string& name) {
  std::uint64_t hsh = 1469598103934665603ull;
  for (unsigned char c : name) hsh = (hsh ^ c) * 1099511628211ull;
  std::uint64_t z = base ^ hsh;
  z += 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

void ViewSampleOptions::Check() const {
  render.Check();
  noise.Check();
}

SampleRecord MakeViewSample(const SceneRecord& scene, const PlannedPose& planned, double pivot_z_m,
                            const ViewSampleOptions& o) {
  const ViewPose& pose = planned.pose;
  const Eigen::Matrix4d t_view = ViewTransform(pose, pivot_z_m);
  const bool from_a = scene.b_origin == "synthesized";
  const Frame& source = from_a ? scene.a : scene.b;
  SampleRecord s;
  s.scene = scene.name;
  s.name = ViewSampleName(pose);
  s.kind = SampleKind::kView;
  s.gt = scene.gt;
  s.pose = pose;
  s.pivot_z_m = pivot_z_m;
  s.rotation_deg = s.reference_angle_deg = std::numeric_limits<double>::quiet_NaN();
  s.H_sample_from_a.setConstant(std::numeric_limits<double>::quiet_NaN());
  s.T_sample_from_a = t_view * scene.T_b_from_a;
  // A synthesized B is A plus noise, so A is moved by T_view (= T_sample_from_a); a captured B is
  // moved by T_view (T_sample_from_a = T_view T_b_from_a).
  RenderedView view = RenderView(source, t_view, o.render);
  s.overlap = ViewOverlap(scene.a, s.T_sample_from_a, view, o.render);
  s.image_mask = view.image_mask;
  Json prov{{"pose_source", planned.source},
            {"pivot_z_m", pivot_z_m},
            {"rendered_from", from_a ? "A" : "B"},
            {"render",
             {{"rule", "pixel-grid mesh, z-buffer, nearest vertex (dataset/SCHEMA.md)"},
              {"max_edge_jump", o.render.max_edge_jump},
              {"near_m", o.render.near_m},
              {"max_triangle_px", o.render.max_triangle_px},
              {"triangles", view.triangles},
              {"isolated_points", view.isolated_points}}}};
  if (planned.source == "random") prov["random_seed"] = planned.random_seed;
  if (from_a && o.add_noise) {
    KinectNoiseOptions noise = o.noise;
    noise.random_seed = SeedFor(o.noise.random_seed, s.Id());
    s.frame = SynthesizeKinectB(view.frame, noise);
    // The noise model also perturbs colour everywhere; where nothing was drawn there is no image.
    for (std::size_t p = 0; p < s.frame.Pixels(); ++p)
      if (!s.image_mask[p]) s.frame.rgb[3 * p] = s.frame.rgb[3 * p + 1] = s.frame.rgb[3 * p + 2] = 0;
    prov["noise"] = "kinect";
    prov["noise_model"] = noise.ToJson();
    prov["noise_base_seed"] = o.noise.random_seed;
  } else {
    s.frame = std::move(view.frame);
    prov["noise"] = from_a ? "none" : "sensor (captured B, nothing added)";
  }
  s.view_meta = prov;
  if (s.frame.CountValid() == 0) throw Error("scene " + scene.name + ": pose " + s.name + " sees nothing of the scene");
  return s;
}

}  // namespace mdreg
