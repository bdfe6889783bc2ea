// The HDF5 catalogue of scenes and ground-truthed samples (schema: dataset/SCHEMA.md). Version 3: an
// index file and part files in <index>.d, a scene or a batch of stored frames each (external links
// of a naming rule, checked before they are followed); versions 1, 2: one file.
// Readers open it read-only; a writer writes new files by temporary names and renames them into
// place on Commit() (version 3: only the parts it changes, then the index, whose rename commits),
// so the previous catalogue survives a crash or kill mid-write.
#pragma once
#include <Eigen/Core>
#include <memory>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "mdreg/frame.hpp"
#include "mdreg/metadata.hpp"
#include "mdreg/view.hpp"

namespace mdreg {

inline constexpr const char* kCatalogueSchema = "mdreg.catalogue";
// Version 3 (an index and part files, dataset/SCHEMA.md "Edits in O(edit)") is what new catalogues
// are; version 2 (one file) is still read and edited as it is (`mdreg-dataset upgrade` converts it),
// and MDREG_CATALOGUE_VERSION=2 creates one. An edited version-1 file becomes version 2.
inline constexpr int kCatalogueVersion = 3;
inline constexpr int kFileCatalogueVersion = 2;
inline constexpr int kOldestCatalogueVersion = 1;  // still read: its samples are kind "rotation"

// exact: synthesized or static B; estimated: residual measured by our ICP; mocap: residual from an
// external motion-capture trajectory (TUM RGB-D, ETH3D SLAM), independent of any estimator.
enum class GroundTruth { kExact, kEstimated, kMocap };
const char* ToString(GroundTruth gt);
GroundTruth ParseGroundTruth(const std::string& text);  // throws mdreg::Error on an unknown kind

// What a sample's motion is, by construction (dataset/SCHEMA.md "Sample kinds"):
// rotation: a static scene's B rotated about the optical axis (`rotate`): in-plane, exactly;
// view: a new virtual camera pose (`view`); pair: B as captured, T_sample_from_a = T_b_from_a
// (ingest of a real pair, import-tum, `pair-samples`); pair_rotation: a moving scene's B rotated
// about the optical axis, so its motion is the rotation composed with the real motion.
// Only kRotation is in-plane: every other kind is scored in SE(3).
enum class SampleKind { kRotation, kView, kPair, kPairRotation };
const char* ToString(SampleKind kind);
SampleKind ParseSampleKind(const std::string& text);  // throws mdreg::Error naming the kinds
inline bool IsInPlane(SampleKind kind) { return kind == SampleKind::kRotation; }
// The kind `rotate` gives a scene's samples: in-plane only when B did not move.
inline SampleKind RotationKindFor(bool scene_is_static) {
  return scene_is_static ? SampleKind::kRotation : SampleKind::kPairRotation;
}
inline constexpr const char* kPairSampleName = "pair";

struct SceneRecord {
  std::string name;
  Frame a, b;            // both carry the scene intrinsics
  std::string b_origin;  // "captured" | "synthesized"
  GroundTruth gt = GroundTruth::kExact;
  bool is_static = true;
  // Measured residual motion B <- A (identity for synthesized B).
  Eigen::Matrix4d T_b_from_a = Eigen::Matrix4d::Identity();
  Json meta = Json::object();  // provenance, capture metadata, noise model, residual, seeds
  // Frames of a recorded sequence are stored once, in /frames/<key> (SCHEMA.md "Frames"): a
  // non-empty key makes A (B) hard links to that frame, written from `a` (`b`) unless the
  // catalogue holds it already (then `a` (`b`) needs only its width and height). Empty: A (B) is
  // stored in the scene itself. Not read back (LoadScene leaves them empty).
  std::string a_frame_key, b_frame_key;
};

struct SampleRecord {
  std::string scene;
  std::string name;  // e.g. rot_+005.00, view_y+10.0_p-05.0_r+00.0_tx+0.000_ty+0.000_tz+0.200, pair
  SampleKind kind = SampleKind::kRotation;
  double rotation_deg = 0;  // rotation kinds: simulated rotation of B about the optical axis; else NaN
  GroundTruth gt = GroundTruth::kExact;
  double reference_angle_deg = 0;  // rotation: 2D reference, rotation + residual's optical-axis component; view: NaN
  // view only (NaN / zero for rotation samples): fraction of A's valid pixels visible, the pose,
  // its pivot depth and the provenance (pose source, seeds, noise, render rule) as JSON.
  double overlap = std::numeric_limits<double>::quiet_NaN();
  ViewPose pose;
  double pivot_z_m = std::numeric_limits<double>::quiet_NaN();
  Json view_meta = Json::object();
  Frame frame;                                                    // the rotated B
  std::vector<std::uint8_t> image_mask;                           // H x W, 1 where the rotated image has data
  Eigen::Matrix3d H_sample_from_a = Eigen::Matrix3d::Identity();  // view: all NaN (no homography)
  Eigen::Matrix4d T_sample_from_a = Eigen::Matrix4d::Identity();
  std::string Id() const { return scene + "/" + name; }
};

struct SampleInfo {
  std::string scene, name;
  SampleKind kind = SampleKind::kRotation;
  double rotation_deg = 0, reference_angle_deg = 0;  // NaN for view and pair samples
  double overlap = std::numeric_limits<double>::quiet_NaN();
  GroundTruth gt = GroundTruth::kExact;
  std::string Id() const { return scene + "/" + name; }
};

std::string SampleName(double rotation_deg);  // rot_+005.00

// Which of a scene's frames LoadScene reads (the skipped ones keep their size, not their pixels).
enum class SceneFrames { kNone, kA, kBoth };

// Of a scene's meta, what a summary keeps and `info` lists: the fields the schema table's
// summary_meta names, those present with the type it names (others are left out).
Json SummaryMetaOf(const Json& meta);

// Version 3: what the index records of a scene (SCHEMA.md "Scene summaries"): the scene without its
// frames (its meta: only the fields `info` lists, the schema table's summary_meta), its samples as
// Samples() lists them, and the frames its part stores itself.
struct SceneSummary {
  SceneRecord scene;
  std::vector<SampleInfo> samples;
  std::size_t frames = 0;
  std::string part;  // the part file it summarizes
};

class Catalogue {
 public:
  // Read-only. Throws mdreg::Error naming the file: missing, not HDF5, wrong schema or version.
  static Catalogue Open(const std::string& path);
  ~Catalogue();
  Catalogue(Catalogue&&) noexcept;
  Catalogue& operator=(Catalogue&&) noexcept;

  const std::string& path() const;
  Json attributes() const;  // root attributes (schema, version, tool version, ...)
  std::vector<std::string> Scenes() const;
  bool HasScene(const std::string& name) const;
  // A and B frames, metadata and residual; `with_frames=false` skips the pixel data.
  SceneRecord LoadScene(const std::string& name, bool with_frames = true) const;
  // The evaluator needs A only: B's pixels are neither read nor decompressed.
  SceneRecord LoadScene(const std::string& name, SceneFrames frames) const;
  // Per scene: rotation (and pair_rotation) samples by rotation_deg, then view samples by name,
  // then the pair sample.
  std::vector<SampleInfo> Samples(const std::string& scene = "") const;
  // The frames the file stores: distinct rgb datasets (one linked from several places, as a shared
  // frame or a pair sample is, counts once).
  std::size_t StoredFrames() const;
  // The bytes of the file, and of every part its index names (version 3).
  std::uintmax_t StoredBytes() const;
  // Version 3: the scene's summary from the index alone (no part is opened); false when the index
  // has none for it (an index written before summaries, or a summary too large to keep).
  bool Summary(const std::string& scene, SceneSummary* out) const;
  // Version 3: how the scene's summary disagrees with what its part holds (the fields named), or ""
  // when it agrees or there is none in use. Reads the part; `verify` reports it as a problem.
  std::string SummaryMismatch(const std::string& scene) const;
  // Version 3: the directory of its parts (<catalogue_id>.parts beside the index); "" otherwise.
  std::string PartsDirectory() const;
  SampleRecord LoadSample(const std::string& scene, const std::string& name) const;
  SampleRecord LoadSample(const std::string& id) const;  // "scene/name"

 private:
  struct Impl;
  explicit Catalogue(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// How long a writer waits for another writer of the same catalogue (s).
inline constexpr double kDefaultLockTimeoutS = 600;

// One writer at a time: the editor holds an exclusive lock (flock on .<name>.lock beside the
// catalogue, links resolved) from construction until it is destroyed. Edits go to a copy
// (.<name>.tmp-<pid>-<n>) that Commit() closes, checks, fsyncs and renames over the file a
// symbolic link names (the link stays a link); an uncommitted or failed editor removes its copy
// and leaves the catalogue as it was. Version 3: the copy is of the index, and each scene edited
// or added (and the frames added) is a new part file under a new generation, renamed into place
// before the index; orphan parts (named by no index) are removed when an editor opens.
class CatalogueEditor {
 public:
  // Creates the catalogue if it does not exist. Waits up to lock_timeout_s for another writer.
  // Throws mdreg::Error if the directory is not writable, the file is read-only or not a
  // catalogue, or the lock is not free in time.
  explicit CatalogueEditor(const std::string& path, double lock_timeout_s = kDefaultLockTimeoutS);
  // upgrade: a new version-3 index (the root attributes of the existing file kept) with no scenes,
  // for UpgradeCatalogue to fill; Commit replaces the old file with it.
  CatalogueEditor(const std::string& path, double lock_timeout_s, bool upgrade);
  ~CatalogueEditor();
  CatalogueEditor(const CatalogueEditor&) = delete;
  CatalogueEditor& operator=(const CatalogueEditor&) = delete;

  bool HasScene(const std::string& name) const;
  std::vector<std::string> Scenes() const;
  SceneRecord LoadScene(const std::string& name, bool with_frames = true) const;
  void RemoveScene(const std::string& name);
  void AddScene(const SceneRecord& scene);  // throws if it exists
  // Whether /frames/<key> exists (SceneRecord::a_frame_key): then its pixels need not be loaded;
  // width and height (if given) receive its size.
  bool HasFrame(const std::string& key, int* width = nullptr, int* height = nullptr) const;
  bool HasSample(const std::string& scene, const std::string& name) const;
  // Throws if a sample of that name exists, unless replace is true.
  void AddSample(const SampleRecord& sample, bool replace = false);
  // The scene's pair sample (kind pair, named kPairSampleName): B as captured, its rgb and xyz
  // hard links to the scene's B datasets (stored once), T_sample_from_a = T_b_from_a. Throws for a
  // scene whose B was synthesized. Returns false (and writes nothing) when it exists and !replace.
  bool AddPairSample(const std::string& scene, bool replace = false);
  // Version 3: writes the summary (SCHEMA.md "Scene summaries") of every scene whose index entry
  // has none, one that cannot be parsed, one of another part or one that differs from its committed
  // part, from that part; returns how many. `removed`: those it removed and could not replace (the
  // new one over max_json_bytes). Commit writes them.
  std::size_t SummarizeMissing(std::size_t* removed = nullptr);
  void Commit();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// `mdreg-dataset upgrade`: a catalogue of schema version 1 or 2 rewritten as version 3 (every scene
// and sample, the same arrays; frames stored once stay stored once), under the lock, committed by
// the rename of the new index over the old file. Returns the version now; `report` says what was done.
int UpgradeCatalogue(const std::string& path, double lock_timeout_s, std::string* report);

// `mdreg-dataset remove`: the catalogue file removed under its locks and, for version 3, every part
// that no other index of the same catalogue_id in its directory names (a copy keeps its parts),
// then the parts directory if nothing else is left in it. A symbolic link is refused (remove its
// target). `report` says what was removed.
void RemoveCatalogue(const std::string& path, double lock_timeout_s, std::string* report);

}  // namespace mdreg
