// HDF5 catalogue (schema in dataset/SCHEMA.md). HDF5's C++ API is used directly: the layout is
// ours and small, and h5py must read it without mdreg, so no wrapper library sits between.
#include "mdreg/catalogue.hpp"

#include <H5Cpp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <limits>
#include <random>
#include <string_view>

#include "catalogue_validate.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/h5_checked.hpp"
#include "mdreg/version.hpp"

namespace fs = std::filesystem;

namespace mdreg {

const char* ToString(GroundTruth gt) {
  switch (gt) {
    case GroundTruth::kExact:
      return "exact";
    case GroundTruth::kEstimated:
      return "estimated";
    case GroundTruth::kMocap:
      return "mocap";
  }
  return "?";
}

GroundTruth ParseGroundTruth(const std::string& text) {
  for (GroundTruth gt : {GroundTruth::kExact, GroundTruth::kEstimated, GroundTruth::kMocap})
    if (text == ToString(gt)) return gt;
  throw Error("ground truth '" + text + "' is not exact, estimated or mocap");
}

const char* ToString(SampleKind kind) {
  switch (kind) {
    case SampleKind::kRotation:
      return "rotation";
    case SampleKind::kView:
      return "view";
    case SampleKind::kPair:
      return "pair";
    case SampleKind::kPairRotation:
      return "pair_rotation";
  }
  return "?";
}

SampleKind ParseSampleKind(const std::string& text) {
  for (SampleKind k : {SampleKind::kRotation, SampleKind::kView, SampleKind::kPair, SampleKind::kPairRotation})
    if (text == ToString(k)) return k;
  throw Error("sample kind '" + text + "' is not rotation, view, pair or pair_rotation");
}

std::string SampleName(double rotation_deg) {
  char buf[32];
  if (rotation_deg == 0) rotation_deg = 0;  // no "-000.00"
  std::snprintf(buf, sizeof buf, "rot_%+07.2f", rotation_deg);
  return buf;
}

namespace {

struct Silence {
  Silence() { H5::Exception::dontPrint(); }
};
const Silence kSilence;

std::string NowUtc() {
  std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

// Identifies a catalogue across copies and renames, so results can name the one they came from.
std::string RandomId() {
  std::random_device rd;
  char buf[40];
  std::snprintf(buf, sizeof buf, "%08x%08x%08x%08x", rd(), rd(), rd(), rd());
  return buf;
}

H5::StrType VarString() {
  H5::StrType t(H5::PredType::C_S1, H5T_VARIABLE);
  t.setCset(H5T_CSET_UTF8);
  return t;
}

template <class Obj>
void SetAttr(Obj& obj, const std::string& name, const std::string& value) {
  if (obj.attrExists(name)) obj.removeAttr(name);
  H5::Attribute a = obj.createAttribute(name, VarString(), H5::DataSpace(H5S_SCALAR));
  a.write(VarString(), value);
}
template <class Obj>
void SetAttr(Obj& obj, const std::string& name, double value) {
  if (obj.attrExists(name)) obj.removeAttr(name);
  H5::Attribute a = obj.createAttribute(name, H5::PredType::NATIVE_DOUBLE, H5::DataSpace(H5S_SCALAR));
  a.write(H5::PredType::NATIVE_DOUBLE, &value);
}
template <class Obj>
void SetAttrInt(Obj& obj, const std::string& name, long long value) {
  if (obj.attrExists(name)) obj.removeAttr(name);
  H5::Attribute a = obj.createAttribute(name, H5::PredType::NATIVE_LLONG, H5::DataSpace(H5S_SCALAR));
  a.write(H5::PredType::NATIVE_LLONG, &value);
}

template <class Obj>
bool HasAttr(const Obj& obj, const std::string& name) {
  return const_cast<Obj&>(obj).attrExists(name);
}
template <class Obj>
std::string GetAttrString(const Obj& obj, const std::string& name) {
  H5::Attribute a = const_cast<Obj&>(obj).openAttribute(name);
  std::string value;
  H5::StrType t = a.getStrType();
  if (t.isVariableStr()) {
    a.read(VarString(), value);
  } else {
    std::vector<char> buf(t.getSize() + 1, 0);
    a.read(t, buf.data());
    value.assign(buf.data());
  }
  return value;
}
template <class Obj>
double GetAttrDouble(const Obj& obj, const std::string& name) {
  H5::Attribute a = const_cast<Obj&>(obj).openAttribute(name);
  double v = 0;
  a.read(H5::PredType::NATIVE_DOUBLE, &v);
  return v;
}

bool HasChild(const H5::Group& g, const std::string& name) {
  return H5Lexists(g.getId(), name.c_str(), H5P_DEFAULT) > 0;
}

// The group's link names, sorted, in one pass.
std::vector<std::string> Children(const H5::Group& g) {
  std::vector<std::string> names = LinkNames(g.getId());
  std::sort(names.begin(), names.end());
  return names;
}

// Pixel arrays (H x W or H x W x 3) in chunks of 120 rows and one channel, more rows when a row is
// so narrow that a chunk would fall below the schema's min_chunk_bytes (readers refuse smaller
// chunks: a file of tiny chunks is a memory bomb). Deflate without shuffle: measured on real TUM
// frames (tools/bench/dataset/encoding.py, SCHEMA.md "Frame encoding") one channel a chunk stores
// xyz in 0.71 MB instead of 1.91 MB (interleaved, shuffled, level 1) and rgb in 0.59 MB instead of
// 0.70; shuffle made float32 xyz larger. Level 4 for float data (0.82 MB at level 1), 1 for bytes.
H5::DSetCreatPropList Compressed(const std::vector<hsize_t>& dims, std::size_t element_bytes) {
  H5::DSetCreatPropList p;
  std::vector<hsize_t> chunk = dims;
  if (chunk.size() == 3) chunk[2] = 1;
  const hsize_t row_bytes = element_bytes * (dims.size() > 1 ? dims[1] : 1);
  const hsize_t min_bytes = CatalogueSchemaTable()["min_chunk_bytes"].get<hsize_t>();
  const hsize_t min_rows = (min_bytes + row_bytes - 1) / std::max<hsize_t>(row_bytes, 1);
  chunk[0] = std::min<hsize_t>(dims[0], std::max<hsize_t>(120, min_rows));
  hsize_t chunk_bytes = element_bytes, all_bytes = element_bytes;
  for (std::size_t i = 0; i < dims.size(); ++i) chunk_bytes *= chunk[i], all_bytes *= dims[i];
  if (chunk_bytes < std::min(min_bytes, all_bytes)) chunk = dims;  // a small frame: one chunk
  p.setChunk(static_cast<int>(chunk.size()), chunk.data());
  p.setDeflate(element_bytes > 1 ? 4 : 1);
  return p;
}

void WriteText(H5::Group& g, const std::string& name, const std::string& text) {
  if (HasChild(g, name)) g.unlink(name);
  H5::DataSet d = g.createDataSet(name, VarString(), H5::DataSpace(H5S_SCALAR));
  d.write(text, VarString());
}
// A scalar string dataset, variable- or fixed-length (h5py writes either); its length was checked
// against the schema's limit when the catalogue was opened.
std::string ReadTextDataset(const H5::Group& g, const std::string& name) {
  H5::DataSet d = g.openDataSet(name);
  std::string text;
  H5::StrType type = d.getStrType();
  if (type.isVariableStr()) {
    d.read(text, VarString());
    return text;
  }
  std::vector<char> buf(type.getSize() + 1, 0);
  d.read(buf.data(), type);
  return buf.data();
}

template <class Matrix>
void WriteMatrix(H5::Group& g, const std::string& name, const Matrix& m, const std::string& unit) {
  hsize_t dims[2] = {static_cast<hsize_t>(m.rows()), static_cast<hsize_t>(m.cols())};
  Eigen::Matrix<double, Matrix::RowsAtCompileTime, Matrix::ColsAtCompileTime, Eigen::RowMajor> row = m;
  H5::DataSet d = g.createDataSet(name, H5::PredType::IEEE_F64LE, H5::DataSpace(2, dims));
  d.write(row.data(), H5::PredType::NATIVE_DOUBLE);
  SetAttr(d, "unit", unit);
}
template <int R, int C>
Eigen::Matrix<double, R, C> ReadMatrix(const H5::Group& g, const std::string& name) {
  H5::DataSet d = g.openDataSet(name);
  hsize_t dims[2] = {0, 0};
  if (d.getSpace().getSimpleExtentNdims() != 2) throw Error("dataset " + name + " is not 2-D");
  d.getSpace().getSimpleExtentDims(dims);
  if (dims[0] != R || dims[1] != C) throw Error("dataset " + name + " has the wrong shape");
  Eigen::Matrix<double, R, C, (C > 1 ? Eigen::RowMajor : Eigen::ColMajor)> row;
  d.read(row.data(), H5::PredType::NATIVE_DOUBLE);
  return row;
}

void WriteFrame(H5::Group& parent, const std::string& name, const Frame& f) {
  H5::Group g = parent.createGroup(name);
  std::vector<hsize_t> dims = {static_cast<hsize_t>(f.height), static_cast<hsize_t>(f.width), 3};
  H5::DataSet rgb = g.createDataSet("rgb", H5::PredType::STD_U8LE, H5::DataSpace(3, dims.data()), Compressed(dims, 1));
  rgb.write(f.rgb.data(), H5::PredType::NATIVE_UINT8);
  SetAttr(rgb, "layout", "H x W x 3, R G B, row-major");
  H5::DataSet xyz =
      g.createDataSet("xyz", H5::PredType::IEEE_F32LE, H5::DataSpace(3, dims.data()), Compressed(dims, 4));
  xyz.write(f.xyz.data(), H5::PredType::NATIVE_FLOAT);
  SetAttr(xyz, "unit", "m");
  SetAttr(xyz, "frame", "camera: x right, y down, z forward");
  SetAttr(xyz, "invalid", "NaN");
}

constexpr char kFramesGroup[] = "frames";

// A (B) of a scene as hard links to /frames/<key>/rgb and xyz (SCHEMA.md "Frames").
void LinkFrame(const H5::H5File& file, H5::Group& scene, const std::string& name, const std::string& key) {
  H5::Group g = scene.createGroup(name);
  for (const char* d : {"rgb", "xyz"}) {
    const std::string from = std::string("/") + kFramesGroup + "/" + key + "/" + d;
    if (H5Lcreate_hard(file.getId(), from.c_str(), g.getId(), d, H5P_DEFAULT, H5P_DEFAULT) < 0)
      throw Error("cannot link " + name + "/" + d + " to " + from);
  }
}

// Stores `f` as /frames/<key> unless it is there (then its size must be the scene's), and links
// the scene's `name` (A or B) to it.
void StoreSharedFrame(H5::H5File& file, H5::Group& scene, const std::string& name, const std::string& key,
                      const Frame& f, const std::string& where) {
  CheckPlainName(key, "frame key");
  H5::Group root = file.openGroup("/");
  H5::Group frames = HasChild(root, kFramesGroup) ? root.openGroup(kFramesGroup) : root.createGroup(kFramesGroup);
  if (HasChild(frames, key)) {
    H5::Group g = frames.openGroup(key);
    const long long w = static_cast<long long>(GetAttrDouble(g, "width"));
    const long long h = static_cast<long long>(GetAttrDouble(g, "height"));
    if (w != f.width || h != f.height)
      throw Error(where + ": stored frame /frames/" + key + " is " + std::to_string(w) + "x" + std::to_string(h) +
                  ", the scene " + std::to_string(f.width) + "x" + std::to_string(f.height));
  } else {
    f.Check(where);
    WriteFrame(frames, key, f);
    H5::Group g = frames.openGroup(key);
    SetAttrInt(g, "width", f.width);
    SetAttrInt(g, "height", f.height);
  }
  LinkFrame(file, scene, name, key);
}

Frame ReadFrame(const H5::Group& parent, const std::string& name, const Intrinsics& k) {
  H5::Group g = parent.openGroup(name);
  H5::DataSet rgb = g.openDataSet("rgb"), xyz = g.openDataSet("xyz");
  hsize_t dims[3] = {0, 0, 0};
  if (xyz.getSpace().getSimpleExtentNdims() != 3) throw Error(name + "/xyz is not H x W x 3");
  xyz.getSpace().getSimpleExtentDims(dims);
  hsize_t rdims[3] = {0, 0, 0};
  if (rgb.getSpace().getSimpleExtentNdims() != 3) throw Error(name + "/rgb is not H x W x 3");
  rgb.getSpace().getSimpleExtentDims(rdims);
  if (dims[2] != 3 || rdims[0] != dims[0] || rdims[1] != dims[1] || rdims[2] != 3)
    throw Error(name + ": rgb and xyz shapes disagree");
  Frame f = Frame::Allocate(static_cast<int>(dims[1]), static_cast<int>(dims[0]), k);
  xyz.read(f.xyz.data(), H5::PredType::NATIVE_FLOAT);
  rgb.read(f.rgb.data(), H5::PredType::NATIVE_UINT8);
  return f;
}

Intrinsics ReadIntrinsics(const H5::Group& scene) {
  H5::DataSet d = scene.openDataSet("intrinsics");
  if (d.getSpace().getSimpleExtentNdims() != 1 || d.getSpace().getSimpleExtentNpoints() != 4)
    throw Error("intrinsics is not 4 numbers (fx, fy, cx, cy)");
  double v[4];
  d.read(v, H5::PredType::NATIVE_DOUBLE);
  Intrinsics k{v[0], v[1], v[2], v[3]};
  k.Check();
  return k;
}

GroundTruth ParseGt(const std::string& s, const std::string& where) {
  try {
    return ParseGroundTruth(s);
  } catch (const Error& e) {
    throw Error(where + ": gt attribute: " + e.what());
  }
}

// Schema 2: `kind` on every sample; version 1 has rotation samples only. Writers before the pair
// kinds gave a moving scene's rotated B kind "rotation" too: on a scene that is not static it reads
// as pair_rotation (its motion is not in-plane by construction; SCHEMA.md "Sample kinds").
SampleKind ReadKind(const H5::Group& sg, int version, bool scene_static, const std::string& where) {
  SampleKind kind = SampleKind::kRotation;
  if (!HasAttr(sg, "kind")) {
    if (version >= 2) throw Error(where + ": schema version 2 sample has no attribute kind");
  } else {
    try {
      kind = ParseSampleKind(GetAttrString(sg, "kind"));
    } catch (const Error& e) {
      throw Error(where + ": kind attribute: " + e.what());
    }
  }
  return kind == SampleKind::kRotation ? RotationKindFor(scene_static) : kind;
}

// A JSON field (meta_json, view_json) nested deeper than the table's max_json_depth is refused while parsing: printing
// or copying a JSON value recurses, and a million nested arrays overflowed the stack.
Json ParseMetaJson(const std::string& text, const std::string& where) {
  const int max_depth = CatalogueSchemaTable()["max_json_depth"].get<int>();
  // nlohmann passes the depth outside the value being started: the outermost [] or {} is 0.
  try {
    return Json::parse(text, [&](int depth, Json::parse_event_t, Json&) {
      if (depth >= max_depth)
        throw Error(Printable(where) + ": JSON nested deeper than " + std::to_string(max_depth) +
                    " levels; expected provenance "
                    "(dataset/SCHEMA.md meta_json)");
      return true;
    });
  } catch (const nlohmann::json::parse_error& e) {  // it quotes the bytes it read: shown as \xNN
    throw Error(Printable(where) + ": is not JSON (" + Printable(e.what()) + ")");
  }
}

const char* const kPoseAttrs[] = {"yaw_deg", "pitch_deg", "roll_deg", "tx_m", "ty_m", "tz_m"};

double* PoseField(ViewPose& p, int i) {
  double* f[] = {&p.yaw_deg, &p.pitch_deg, &p.roll_deg, &p.tx_m, &p.ty_m, &p.tz_m};
  return f[i];
}

// The view attributes (overlap, pose, pivot, provenance); a view sample must have them all.
void ReadViewAttrs(const H5::Group& sg, const std::string& where, SampleRecord* s) {
  for (const char* a : {"overlap", "pivot_z_m", "view_json"})
    if (!HasAttr(sg, a)) throw Error(where + ": view sample has no attribute " + a);
  s->overlap = GetAttrDouble(sg, "overlap");
  s->pivot_z_m = GetAttrDouble(sg, "pivot_z_m");
  for (int i = 0; i < 6; ++i) {
    if (!HasAttr(sg, kPoseAttrs[i])) throw Error(where + ": view sample has no attribute " + kPoseAttrs[i]);
    *PoseField(s->pose, i) = GetAttrDouble(sg, kPoseAttrs[i]);
  }
  s->view_meta = ParseMetaJson(GetAttrString(sg, "view_json"),
                               "/scenes/" + s->scene + "/samples/" + s->name + " attribute 'view_json'");
}

int FileVersion(const H5::H5File& file) {
  return static_cast<int>(GetAttrDouble(file.openGroup("/"), "schema_version"));
}

// The whole structure against the schema table (catalogue_validate.cpp), before any data is read.
// Returns the file's schema version (kOldestCatalogueVersion..kCatalogueVersion).
int CheckSchema(const H5::H5File& file, const std::string& path) {
  ValidateCatalogue(file.getId(), path);
  return FileVersion(file);
}

SceneFrames FramesFor(bool with_frames) { return with_frames ? SceneFrames::kBoth : SceneFrames::kNone; }

SceneRecord ReadScene(const H5::H5File& file, const std::string& name, SceneFrames frames) {
  H5::Group scenes = file.openGroup("/scenes");
  if (!HasChild(scenes, name)) throw Error("no scene '" + name + "' in the catalogue");
  H5::Group g = scenes.openGroup(name);
  SceneRecord s;
  s.name = name;
  const Intrinsics k = ReadIntrinsics(g);
  s.b_origin = GetAttrString(g, "b_origin");
  s.gt = ParseGt(GetAttrString(g, "gt"), "scene " + name);
  s.is_static = GetAttrDouble(g, "static") != 0;
  s.T_b_from_a = ReadMatrix<4, 4>(g, "T_b_from_a");
  s.meta = ParseMetaJson(ReadTextDataset(g, "meta_json"), "/scenes/" + name + "/meta_json");
  s.a.intrinsics = s.b.intrinsics = k;
  if (frames != SceneFrames::kBoth) {
    s.a.width = s.b.width = static_cast<int>(GetAttrDouble(g, "width"));
    s.a.height = s.b.height = static_cast<int>(GetAttrDouble(g, "height"));
  }
  if (frames != SceneFrames::kNone) s.a = ReadFrame(g, "A", k);
  if (frames == SceneFrames::kBoth) s.b = ReadFrame(g, "B", k);
  return s;
}

std::vector<SampleInfo> ListSamples(const H5::H5File& file, const std::string& only) {
  std::vector<SampleInfo> out;
  const int version = FileVersion(file);
  H5::Group scenes = file.openGroup("/scenes");
  // One scene's samples without listing every scene (verify asks for each scene in turn).
  const std::vector<std::string> names =
      only.empty() ? Children(scenes) : std::vector<std::string>(HasChild(scenes, only) ? 1 : 0, only);
  for (const std::string& scene : names) {
    H5::Group g = scenes.openGroup(scene);
    if (!HasChild(g, "samples")) continue;
    H5::Group samples = g.openGroup("samples");
    const bool scene_static = GetAttrDouble(g, "static") != 0;
    std::vector<SampleInfo> here;
    for (const std::string& name : Children(samples)) {
      H5::Group sg = samples.openGroup(name);
      SampleInfo info;
      info.scene = scene;
      info.name = name;
      info.rotation_deg = GetAttrDouble(sg, "rotation_deg");
      info.reference_angle_deg = GetAttrDouble(sg, "reference_angle_deg");
      info.gt = ParseGt(GetAttrString(sg, "gt"), "sample " + scene + "/" + name);
      info.kind = ReadKind(sg, version, scene_static, "sample " + scene + "/" + name);
      if (HasAttr(sg, "overlap")) info.overlap = GetAttrDouble(sg, "overlap");
      here.push_back(info);
    }
    // Rotation samples by angle; view and pair samples have NaN rotations: by name after them.
    auto rank = [](SampleKind k) {
      return k == SampleKind::kRotation || k == SampleKind::kPairRotation ? 0 : k == SampleKind::kView ? 1 : 2;
    };
    std::sort(here.begin(), here.end(), [&](const SampleInfo& a, const SampleInfo& b) {
      if (rank(a.kind) != rank(b.kind)) return rank(a.kind) < rank(b.kind);
      if (rank(a.kind) == 0 && a.rotation_deg != b.rotation_deg) return a.rotation_deg < b.rotation_deg;
      return a.name < b.name;
    });
    out.insert(out.end(), here.begin(), here.end());
  }
  if (!only.empty() && out.empty() && !HasChild(scenes, only)) throw Error("no scene '" + only + "' in the catalogue");
  return out;
}

SampleRecord ReadSample(const H5::H5File& file, const std::string& scene, const std::string& name) {
  H5::Group scenes = file.openGroup("/scenes");
  if (!HasChild(scenes, scene)) throw Error("no scene '" + scene + "' in the catalogue");
  H5::Group g = scenes.openGroup(scene);
  if (!HasChild(g, "samples") || !HasChild(g.openGroup("samples"), name))
    throw Error("no sample '" + scene + "/" + name + "' in the catalogue");
  H5::Group sg = g.openGroup("samples").openGroup(name);
  SampleRecord s;
  s.scene = scene;
  s.name = name;
  s.rotation_deg = GetAttrDouble(sg, "rotation_deg");
  s.reference_angle_deg = GetAttrDouble(sg, "reference_angle_deg");
  s.gt = ParseGt(GetAttrString(sg, "gt"), "sample " + scene + "/" + name);
  s.kind = ReadKind(sg, FileVersion(file), GetAttrDouble(g, "static") != 0, "sample " + scene + "/" + name);
  if (s.kind == SampleKind::kView) ReadViewAttrs(sg, "sample " + scene + "/" + name, &s);
  s.frame = ReadFrame(g.openGroup("samples"), name, ReadIntrinsics(g));
  H5::DataSet mask = sg.openDataSet("image_mask");
  s.image_mask.resize(s.frame.Pixels());
  hsize_t dims[2] = {0, 0};
  if (mask.getSpace().getSimpleExtentNdims() != 2)
    throw Error("sample " + scene + "/" + name + ": image_mask is not H x W");
  mask.getSpace().getSimpleExtentDims(dims);
  if (dims[0] != static_cast<hsize_t>(s.frame.height) || dims[1] != static_cast<hsize_t>(s.frame.width))
    throw Error("sample " + scene + "/" + name + ": image_mask shape disagrees with the frame");
  mask.read(s.image_mask.data(), H5::PredType::NATIVE_UINT8);
  s.H_sample_from_a = ReadMatrix<3, 3>(sg, "H_sample_from_a");
  s.T_sample_from_a = ReadMatrix<4, 4>(sg, "T_sample_from_a");
  return s;
}

// A version-1 file edited by this writer becomes version 2: its samples are rotation samples.
void UpgradeToCurrentVersion(H5::H5File& file) {
  if (FileVersion(file) >= kCatalogueVersion) return;
  H5::Group scenes = file.openGroup("/scenes");
  for (const std::string& scene : Children(scenes)) {
    H5::Group g = scenes.openGroup(scene);
    if (!HasChild(g, "samples")) continue;
    H5::Group samples = g.openGroup("samples");
    for (const std::string& name : Children(samples)) {
      H5::Group sg = samples.openGroup(name);
      if (!HasAttr(sg, "kind")) SetAttr(sg, "kind", std::string(ToString(SampleKind::kRotation)));
    }
  }
  H5::Group root = file.openGroup("/");
  SetAttrInt(root, "schema_version", kCatalogueVersion);
}

template <class F>
auto Guard(const std::string& path, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const H5::Exception& e) {
    throw Error(path + ": HDF5 error in " + e.getFuncName() + ": " + e.getDetailMsg());
  } catch (const Error& e) {
    const std::string what = e.what();
    if (what.rfind(path, 0) == 0) throw;
    throw Error(path + ": " + what);
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": bad metadata JSON: " + Printable(e.what()));  // it quotes the bytes it read
  }
}

}  // namespace

// ---------------------------------------------------------------------------------------------
struct Catalogue::Impl {
  std::string path;
  H5::H5File file;
};

Catalogue::Catalogue(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Catalogue::~Catalogue() = default;
Catalogue::Catalogue(Catalogue&&) noexcept = default;
Catalogue& Catalogue::operator=(Catalogue&&) noexcept = default;

Catalogue Catalogue::Open(const std::string& path) {
  DisableHdf5Plugins();
  if (!fs::exists(path)) throw Error(path + ": no such catalogue file");
  if (!fs::is_regular_file(path)) throw Error(path + ": not a regular file; expected an mdreg catalogue (HDF5)");
  return Guard(path, [&] {
    if (!H5::H5File::isHdf5(path)) throw Error(path + ": not an HDF5 file");
    auto impl = std::make_unique<Impl>();
    impl->path = path;
    try {
      impl->file.openFile(path, H5F_ACC_RDONLY);
    } catch (const H5::Exception&) {
      throw Error(path +
                  ": cannot be opened as HDF5 (truncated, corrupt, or locked by a writer); expected an "
                  "mdreg catalogue (dataset/SCHEMA.md)");
    }
    CheckSchema(impl->file, path);
    return Catalogue(std::move(impl));
  });
}

const std::string& Catalogue::path() const { return impl_->path; }

Json Catalogue::attributes() const {
  return Guard(impl_->path, [&] {
    H5::Group root = impl_->file.openGroup("/");
    Json j;
    for (const char* name : {"schema", "catalogue_id", "tool_version", "created_utc", "modified_utc"})
      if (HasAttr(root, name)) j[name] = GetAttrString(root, name);
    j["schema_version"] = static_cast<int>(GetAttrDouble(root, "schema_version"));
    return j;
  });
}

std::vector<std::string> Catalogue::Scenes() const {
  return Guard(impl_->path, [&] { return Children(impl_->file.openGroup("/scenes")); });
}
bool Catalogue::HasScene(const std::string& name) const {
  return Guard(impl_->path, [&] { return HasChild(impl_->file.openGroup("/scenes"), name); });
}
SceneRecord Catalogue::LoadScene(const std::string& name, bool with_frames) const {
  return LoadScene(name, FramesFor(with_frames));
}
SceneRecord Catalogue::LoadScene(const std::string& name, SceneFrames frames) const {
  return Guard(impl_->path, [&] { return ReadScene(impl_->file, name, frames); });
}
std::vector<SampleInfo> Catalogue::Samples(const std::string& scene) const {
  return Guard(impl_->path, [&] { return ListSamples(impl_->file, scene); });
}
namespace {
herr_t CountRgb(hid_t, const char* name, const H5O_info_t* info, void* count) {
  const std::string_view n(name);
  if (info->type == H5O_TYPE_DATASET && (n == "rgb" || (n.size() > 4 && n.substr(n.size() - 4) == "/rgb")))
    ++*static_cast<std::size_t*>(count);
  return 0;
}
}  // namespace

std::size_t Catalogue::StoredFrames() const {
  return Guard(impl_->path, [&] {
    std::size_t count = 0;  // H5Ovisit reports every object once, under one of its names
    if (H5Ovisit2(impl_->file.getId(), H5_INDEX_NAME, H5_ITER_INC, CountRgb, &count, H5O_INFO_BASIC) < 0)
      throw Error("cannot walk the file's objects");
    return count;
  });
}
SampleRecord Catalogue::LoadSample(const std::string& scene, const std::string& name) const {
  return Guard(impl_->path, [&] { return ReadSample(impl_->file, scene, name); });
}
SampleRecord Catalogue::LoadSample(const std::string& id) const {
  const auto slash = id.find('/');
  if (slash == std::string::npos) throw Error("sample id '" + id + "' is not of the form SCENE/SAMPLE");
  return LoadSample(id.substr(0, slash), id.substr(slash + 1));
}

// ---------------------------------------------------------------------------------------------
struct CatalogueEditor::Impl {
  std::string path;    // as given (may be a symbolic link)
  std::string target;  // the file the links name: this is what is replaced
  std::string tmp;
  std::unique_ptr<FileLock> lock;
  // Owned. After a failed close (CloseH5Checked) the wrapper is deliberately leaked: its id is
  // dead, and closing it again would crash.
  std::unique_ptr<H5::H5File> file;
  bool committed = false;

  H5::H5File& File() const {
    if (!file) throw Error(path + ": the catalogue edit was already committed or failed");
    return *file;
  }
  // Closes the file exactly once; throws if HDF5 could not flush or close it (a full disk).
  void CloseFile() {
    if (!file) return;
    const hid_t id = file->getId();
    H5::H5File* wrapper = file.release();
    CloseH5Checked(id, tmp);  // the wrapper's id is now invalid, so deleting it closes nothing
    delete wrapper;
  }
  void Discard() noexcept {
    try {
      CloseFile();
    } catch (...) {
    }
    std::error_code ec;
    if (!tmp.empty()) fs::remove(tmp, ec);
  }
};

namespace {
// Objects left open make H5Fclose fail instead of silently deferring the real close.
H5::FileAccPropList EditorAccess() {
  H5::FileAccPropList fapl;
  // Oldest format that holds our layout, so that any HDF5 >= 1.8 (and h5py) reads it.
  fapl.setLibverBounds(H5F_LIBVER_EARLIEST, H5F_LIBVER_V18);
  fapl.setFcloseDegree(H5F_CLOSE_SEMI);
  return fapl;
}
}  // namespace

CatalogueEditor::CatalogueEditor(const std::string& path, double lock_timeout_s) : impl_(std::make_unique<Impl>()) {
  DisableHdf5Plugins();
  impl_->path = path;
  impl_->target = ResolveLinks(path);
  const std::string& target = impl_->target;
  const std::string shown = target == path ? path : path + " (-> " + target + ")";
  fs::path p(target);
  fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  if (!fs::is_directory(dir)) throw Error(shown + ": directory " + dir.string() + " does not exist");
  if (::access(dir.c_str(), W_OK) != 0) throw Error(shown + ": directory " + dir.string() + " is not writable");
  // One writer at a time, and the copy is taken under the lock: a waiting writer edits the state
  // its predecessor committed, so no update is lost.
  impl_->lock = std::make_unique<FileLock>(LockPathFor(target), lock_timeout_s, "catalogue " + shown);
  if (fs::exists(target) && !fs::is_regular_file(target))
    throw Error(shown + ": exists and is not a regular file; expected an mdreg catalogue (HDF5)");
  // The mode bits too: root may write anything, but a catalogue made read-only is meant to stay.
  if (fs::exists(target) && (::access(target.c_str(), W_OK) != 0 ||
                             (fs::status(target).permissions() & fs::perms::owner_write) == fs::perms::none))
    throw Error(shown + ": the catalogue is read-only (no write permission); nothing was changed");
  impl_->tmp = TempNameBeside(target);
  try {
    Guard(path, [&] {
      if (fs::exists(target)) {
        {
          // Validate before copying so that a foreign file is refused, not overwritten.
          if (!H5::H5File::isHdf5(target)) throw Error(shown + ": exists and is not an HDF5 catalogue");
          H5::H5File check(target, H5F_ACC_RDONLY);
          CheckSchema(check, path);
        }
        std::error_code ec;
        fs::copy_file(target, impl_->tmp, fs::copy_options::overwrite_existing, ec);
        if (ec) throw Error(shown + ": cannot copy the catalogue to " + impl_->tmp + ": " + ec.message());
        impl_->file =
            std::make_unique<H5::H5File>(impl_->tmp, H5F_ACC_RDWR, H5::FileCreatPropList::DEFAULT, EditorAccess());
        UpgradeToCurrentVersion(*impl_->file);
      } else {
        impl_->file =
            std::make_unique<H5::H5File>(impl_->tmp, H5F_ACC_TRUNC, H5::FileCreatPropList::DEFAULT, EditorAccess());
        H5::Group root = impl_->file->openGroup("/");
        SetAttr(root, "schema", std::string(kCatalogueSchema));
        SetAttrInt(root, "schema_version", kCatalogueVersion);
        SetAttr(root, "created_utc", NowUtc());
        SetAttr(root, "catalogue_id", RandomId());
        SetAttr(root, "conventions",
                std::string("see dataset/SCHEMA.md: camera x right, y down, z forward; "
                            "H maps A pixels to sample pixels; angles in degrees"));
        impl_->file->createGroup("/scenes");
      }
      return 0;
    });
  } catch (...) {
    impl_->Discard();  // no temporary copy survives a failed open
    throw;
  }
}

CatalogueEditor::~CatalogueEditor() {
  if (!impl_->committed) impl_->Discard();
}

bool CatalogueEditor::HasScene(const std::string& name) const {
  return Guard(impl_->path, [&] { return HasChild(impl_->File().openGroup("/scenes"), name); });
}
std::vector<std::string> CatalogueEditor::Scenes() const {
  return Guard(impl_->path, [&] { return Children(impl_->File().openGroup("/scenes")); });
}
SceneRecord CatalogueEditor::LoadScene(const std::string& name, bool with_frames) const {
  return Guard(impl_->path, [&] { return ReadScene(impl_->File(), name, FramesFor(with_frames)); });
}

void CatalogueEditor::RemoveScene(const std::string& name) {
  Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (HasChild(scenes, name)) scenes.unlink(name);
    return 0;
  });
}

void CatalogueEditor::AddScene(const SceneRecord& s) {
  CheckPlainName(s.name, "scene name");
  if (s.a_frame_key.empty()) s.a.Check("scene " + s.name + " A");
  if (s.b_frame_key.empty()) s.b.Check("scene " + s.name + " B");
  if (s.a.width != s.b.width || s.a.height != s.b.height)
    throw Error("scene " + s.name + ": A and B have different sizes");
  Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (HasChild(scenes, s.name)) throw Error("scene '" + s.name + "' already exists (use --replace)");
    H5::Group g = scenes.createGroup(s.name);
    SetAttr(g, "b_origin", s.b_origin);
    SetAttr(g, "gt", std::string(ToString(s.gt)));
    SetAttrInt(g, "static", s.is_static ? 1 : 0);
    SetAttrInt(g, "width", s.a.width);
    SetAttrInt(g, "height", s.a.height);
    const Intrinsics& k = s.a.intrinsics;
    double kv[4] = {k.fx, k.fy, k.cx, k.cy};
    hsize_t four = 4;
    H5::DataSet kd = g.createDataSet("intrinsics", H5::PredType::IEEE_F64LE, H5::DataSpace(1, &four));
    kd.write(kv, H5::PredType::NATIVE_DOUBLE);
    SetAttr(kd, "order", "fx, fy, cx, cy");
    SetAttr(kd, "unit", "px");
    WriteMatrix(g, "K", k.K(), "px");
    WriteMatrix(g, "T_b_from_a", s.T_b_from_a, "m (rotation part unitless)");
    WriteText(g, "meta_json", s.meta.dump());
    auto store = [&](const char* part, const Frame& frame, const std::string& key) {
      if (key.empty())
        WriteFrame(g, part, frame);
      else
        StoreSharedFrame(impl_->File(), g, part, key, frame, "scene " + s.name + " " + part);
    };
    store("A", s.a, s.a_frame_key);
    store("B", s.b, s.b_frame_key);
    g.createGroup("samples");
    return 0;
  });
}

bool CatalogueEditor::HasFrame(const std::string& key, int* width, int* height) const {
  return Guard(impl_->path, [&] {
    H5::Group root = impl_->File().openGroup("/");
    if (!HasChild(root, kFramesGroup) || !HasChild(root.openGroup(kFramesGroup), key)) return false;
    H5::Group g = root.openGroup(kFramesGroup).openGroup(key);
    if (width) *width = static_cast<int>(GetAttrDouble(g, "width"));
    if (height) *height = static_cast<int>(GetAttrDouble(g, "height"));
    return true;
  });
}

bool CatalogueEditor::HasSample(const std::string& scene, const std::string& name) const {
  return Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (!HasChild(scenes, scene)) return false;
    H5::Group g = scenes.openGroup(scene);
    return HasChild(g, "samples") && HasChild(g.openGroup("samples"), name);
  });
}

namespace {
// Everything of a sample but its frame: attributes, image_mask, H and T.
void WriteSampleBody(H5::Group& g, const SampleRecord& s) {
  SetAttr(g, "rotation_deg", s.rotation_deg);
  SetAttr(g, "reference_angle_deg", s.reference_angle_deg);
  SetAttr(g, "gt", std::string(ToString(s.gt)));
  SetAttr(g, "kind", std::string(ToString(s.kind)));
  if (s.kind == SampleKind::kView) {
    SetAttr(g, "overlap", s.overlap);
    SetAttr(g, "pivot_z_m", s.pivot_z_m);
    ViewPose pose = s.pose;
    for (int i = 0; i < 6; ++i) SetAttr(g, kPoseAttrs[i], *PoseField(pose, i));
    SetAttr(g, "view_json", s.view_meta.dump());
  }
  hsize_t dims[2] = {static_cast<hsize_t>(s.frame.height), static_cast<hsize_t>(s.frame.width)};
  std::vector<hsize_t> d(dims, dims + 2);
  H5::DataSet m = g.createDataSet("image_mask", H5::PredType::STD_U8LE, H5::DataSpace(2, dims), Compressed(d, 1));
  m.write(s.image_mask.data(), H5::PredType::NATIVE_UINT8);
  WriteMatrix(g, "H_sample_from_a", s.H_sample_from_a, "px");
  WriteMatrix(g, "T_sample_from_a", s.T_sample_from_a, "m (rotation part unitless)");
}
}  // namespace

void CatalogueEditor::AddSample(const SampleRecord& s, bool replace) {
  if (s.name.empty() || s.name.find('/') != std::string::npos || s.name[0] == '.')
    throw Error("sample name '" + s.name + "' is not a plain name");
  if (s.kind == SampleKind::kPair) throw Error("sample " + s.Id() + ": pair samples are written by AddPairSample");
  Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (!HasChild(scenes, s.scene)) throw Error("no scene '" + s.scene + "' for sample " + s.name);
    H5::Group samples = scenes.openGroup(s.scene).openGroup("samples");
    if (HasChild(samples, s.name)) {
      if (!replace) throw Error("sample '" + s.Id() + "' already exists (use --replace to replace it)");
      samples.unlink(s.name);
    }
    s.frame.Check("sample " + s.Id());
    if (s.image_mask.size() != s.frame.Pixels()) throw Error("sample " + s.Id() + ": image_mask has the wrong size");
    if (s.kind == SampleKind::kView && !(s.overlap >= 0 && s.overlap <= 1))
      throw Error("sample " + s.Id() + ": overlap " + std::to_string(s.overlap) + " is not in [0, 1]");
    WriteFrame(samples, s.name, s.frame);
    H5::Group g = samples.openGroup(s.name);
    WriteSampleBody(g, s);
    return 0;
  });
}

bool CatalogueEditor::AddPairSample(const std::string& scene, bool replace) {
  return Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (!HasChild(scenes, scene)) throw Error("no scene '" + scene + "' for a pair sample");
    H5::Group g = scenes.openGroup(scene);
    if (GetAttrString(g, "b_origin") != "captured")
      throw Error("scene " + scene +
                  ": B was synthesized from A, so it has no pair sample (a pair needs a captured B)");
    H5::Group samples = g.openGroup("samples");
    if (HasChild(samples, kPairSampleName)) {
      if (!replace) return false;
      samples.unlink(kPairSampleName);
    }
    SampleRecord s;
    s.scene = scene;
    s.name = kPairSampleName;
    s.kind = SampleKind::kPair;
    s.gt = ParseGt(GetAttrString(g, "gt"), "scene " + scene);
    s.rotation_deg = s.reference_angle_deg = std::numeric_limits<double>::quiet_NaN();
    s.frame.width = static_cast<int>(GetAttrDouble(g, "width"));
    s.frame.height = static_cast<int>(GetAttrDouble(g, "height"));
    s.image_mask.assign(s.frame.Pixels(), 1);                                 // a captured image has data everywhere
    s.H_sample_from_a.setConstant(std::numeric_limits<double>::quiet_NaN());  // parallax: no homography
    s.T_sample_from_a = ReadMatrix<4, 4>(g, "T_b_from_a");
    H5::Group sg = samples.createGroup(kPairSampleName);
    // B's pixels are stored once: the sample's datasets are further (hard) links to them.
    for (const char* d : {"rgb", "xyz"}) {
      const std::string from = "/scenes/" + scene + "/B/" + d;
      if (H5Lcreate_hard(impl_->File().getId(), from.c_str(), sg.getId(), d, H5P_DEFAULT, H5P_DEFAULT) < 0)
        throw Error("scene " + scene + ": cannot link the pair sample's " + d + " to " + from);
    }
    WriteSampleBody(sg, s);
    return true;
  });
}

void CatalogueEditor::Commit() {
  try {
    Guard(impl_->path, [&] {
      {
        H5::Group root = impl_->File().openGroup("/");
        SetAttr(root, "tool_version", std::string(kVersion));
        SetAttr(root, "modified_utc", NowUtc());
      }
      impl_->CloseFile();
      {
        // Read the copy back before it replaces anything: a truncated file never goes into place.
        H5::H5File check(impl_->tmp, H5F_ACC_RDONLY);
        CheckSchema(check, impl_->tmp);
      }
      FsyncPath(impl_->tmp);
      std::error_code ec;
      fs::rename(impl_->tmp, impl_->target, ec);
      if (ec) throw Error("cannot rename " + impl_->tmp + " to " + impl_->target + ": " + ec.message());
      impl_->committed = true;
      const fs::path target(impl_->target);
      FsyncPath(target.has_parent_path() ? target.parent_path().string() : std::string("."));
      return 0;
    });
  } catch (...) {
    if (!impl_->committed) impl_->Discard();
    throw;
  }
}

}  // namespace mdreg
