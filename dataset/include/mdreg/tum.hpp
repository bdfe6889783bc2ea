// Import of TUM RGB-D and ETH3D SLAM sequences: pairs of frames (i, i + N) become scenes whose
// A-to-B motion comes from the sequence's motion-capture trajectory (gt = "mocap").
//
// A sequence directory holds rgb.txt and depth.txt ("timestamp file" lines), groundtruth.txt
// ("timestamp tx ty tz qx qy qz qw": the colour camera's optical centre in the world, camera to
// world), 8-bit colour PNGs and 16-bit depth PNGs (value / depth_factor = metres, 0 = invalid),
// and for ETH3D calibration.txt ("fx fy cx cy"). Lines starting with '#' are comments.
// Association follows TUM's associate.py: colour and depth pair when their timestamps differ by at
// most max_association_dt_s, closest pairs first, each frame used once; the pose is interpolated
// at the depth timestamp (translation linear, rotation slerp). The lists are streamed within the
// limits below (dataset/SCHEMA.md "Input limits"); the files they name must lie inside the
// sequence directory, links resolved, unless allow_outside_root.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "mdreg/catalogue.hpp"
#include "mdreg/fields.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/progress.hpp"

namespace mdreg {

// Limits of the lists (dataset/SCHEMA.md "Input limits"), each refused naming the file (and line).
inline constexpr std::size_t kTumMaxListBytes = std::size_t(256) << 20;  // a list file, bytes
inline constexpr std::size_t kTumMaxLineBytes = 4096;                    // a list line, bytes
inline constexpr std::size_t kTumMaxListEntries = 2000000;               // a list's entries
inline constexpr double kTumMaxPositionM = 1e6;                          // |tx|, |ty|, |tz| of a ground-truth pose (m)

struct TumImportOptions {
  std::string catalogue;               // catalogue file, created if missing
  std::string root;                    // sequence directory
  std::string scene_prefix;            // "" = the directory's name
  int pairs_gap = 1;                   // pairs (i, i + pairs_gap) of usable frames
  int max_pairs = 0;                   // 0 = every pair
  std::string intrinsics;              // "" (calibration.txt, else ros) | fr1 | fr2 | fr3 | ros | fx,fy,cx,cy
  double depth_factor = 5000;          // stored depth units per metre
  double max_association_dt_s = 0.02;  // colour/depth timestamps pair within this (s)
  double max_gt_gap_s = 0.02;          // a frame needs a ground-truth sample this close (s)
  // Not configuration: what this run reads and how it writes.
  bool replace = false;                          // replace scenes of the same names
  bool allow_outside_root = false;               // read listed files outside root (absolute, "..", links)
  double lock_timeout_s = kDefaultLockTimeoutS;  // wait for another writer of the catalogue (s)
  std::string command_line;                      // recorded in meta_json
  void Check() const;                            // throws mdreg::Error naming the bad field
};

// import-tum's parameters (not its paths, names or run switches), as --config / --dump-config
// and mdreg.import_tum(**config) give them.
template <>
struct FieldList<TumImportOptions> {
  template <class Self, class Visitor>
  static void Visit(Self& s, Visitor&& v) {
    v("pairs_gap", s.pairs_gap);
    v("max_pairs", s.max_pairs);
    v("intrinsics", s.intrinsics);
    v("depth_factor", s.depth_factor);
    v("max_association_dt_s", s.max_association_dt_s);
    v("max_gt_gap_s", s.max_gt_gap_s);
  }
};

// Why frames did not become part of a pair, and what was written.
struct TumImportResult {
  std::size_t rgb_frames = 0, depth_frames = 0, gt_poses = 0;
  std::size_t associated = 0;  // colour/depth pairs
  std::size_t unmatched_rgb = 0, unmatched_depth = 0;
  std::size_t skipped_outside_gt = 0;  // depth timestamp before the first or after the last pose
  std::size_t skipped_gt_gap = 0;      // nearest pose more than max_gt_gap_s away
  std::size_t usable_frames = 0;       // associated and with ground truth
  Intrinsics intrinsics;
  std::string intrinsics_source;  // calibration.txt | fr1 | fr2 | fr3 | ros | flag
  int width = 0, height = 0;
  std::vector<std::string> scenes;  // written, in order
  std::size_t frames_stored = 0;    // frames written to /frames (the others were there already)
  bool completed = true;            // false: stopped by progress; then nothing was committed
  double seconds = 0;
};

// Reads, checks and associates the whole sequence first, then writes one catalogue edit that is
// committed only when every pair succeeded (all or nothing). Throws mdreg::Error naming the file
// and line on bad input (missing list, malformed line, non-increasing timestamps, wrong PNG bit
// depth or size, no pair); the catalogue is then unchanged. progress: per pair.
TumImportResult ImportTum(const TumImportOptions& options, const Progress& progress = {});

// TUM's association rule on increasing timestamps: (index in a, index in b) with |a - b| <= max_dt,
// closest first, each index used once; returned in increasing a.
std::vector<std::pair<std::size_t, std::size_t>> AssociateTimestamps(const std::vector<double>& a,
                                                                     const std::vector<double>& b, double max_dt);

}  // namespace mdreg
