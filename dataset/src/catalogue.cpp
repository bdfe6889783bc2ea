// HDF5 catalogue (schema in dataset/SCHEMA.md). HDF5's C++ API is used directly: the layout is
// ours and small, and h5py must read it without mdreg, so no wrapper library sits between.
#include "mdreg/catalogue.hpp"

#include <H5Cpp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <list>
#include <map>
#include <mutex>
#include <optional>
#include <random>
#include <set>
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
    // The C call, with a small conversion buffer: HDF5 callocs its default 1 MiB for each read of a
    // variable-length string, a quarter of `info`'s time on 3000 summaries.
    char* value = nullptr;
    const H5::StrType mem = VarString();
    H5::DSetMemXferPropList xfer;
    if (H5Pset_buffer(xfer.getId(), 4096, nullptr, nullptr) < 0 ||
        H5Dread(d.getId(), mem.getId(), H5S_ALL, H5S_ALL, xfer.getId(), &value) < 0)
      throw Error("cannot read the string dataset " + name);
    if (value) text = value;
    H5free_memory(value);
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

// Links are followed read-only: a scene part's A, B (and a pair sample's rgb, xyz) may be external
// links to a frames part (version 3, checked when the part was opened), which HDF5 would otherwise
// open with the intent of the file holding the link (an editor's part is open for writing).
hid_t ReadOnlyLinks(hid_t access_class) {  // a group or dataset access list (both are link access lists)
  const hid_t p = H5Pcreate(access_class);
  H5Pset_elink_acc_flags(p, H5F_ACC_RDONLY);
  return p;
}
H5::Group OpenGroupReadOnly(const H5::Group& parent, const std::string& name) {
  static const hid_t gapl = ReadOnlyLinks(H5P_GROUP_ACCESS);
  const hid_t id = H5Gopen2(parent.getId(), name.c_str(), gapl);
  if (id < 0) throw Error("cannot open the group " + name);
  H5::Group g(id);  // takes a reference of its own
  H5Gclose(id);
  return g;
}
H5::DataSet OpenDataSetReadOnly(const H5::Group& parent, const std::string& name) {
  static const hid_t dapl = ReadOnlyLinks(H5P_DATASET_ACCESS);
  const hid_t id = H5Dopen2(parent.getId(), name.c_str(), dapl);
  if (id < 0) throw Error("cannot open the dataset " + name);
  H5::DataSet d(id);
  H5Dclose(id);
  return d;
}

Frame ReadFrame(const H5::Group& parent, const std::string& name, const Intrinsics& k) {
  H5::Group g = OpenGroupReadOnly(parent, name);
  H5::DataSet rgb = OpenDataSetReadOnly(g, "rgb"), xyz = OpenDataSetReadOnly(g, "xyz");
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
  // The nesting is measured by one pass over the text before it is parsed (brackets outside
  // strings; nlohmann has no depth limit but a per-token callback, which took half of `info`'s
  // time on 3000 scene summaries). Exact for JSON; text that is no JSON fails the parse anyway.
  int depth = 0;
  bool in_string = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\')
        ++i;
      else if (c == '"')
        in_string = false;
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > max_depth)
        throw Error(Printable(where) + ": JSON nested deeper than " + std::to_string(max_depth) +
                    " levels; expected provenance "
                    "(dataset/SCHEMA.md meta_json)");
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  // A byte-order mark: nlohmann skips it, Python's json (the other reader) refuses it, and JSON
  // text must not begin with one (RFC 8259, 8.1).
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0)
    throw Error(Printable(where) + ": is not JSON (it begins with a byte-order mark)");
  try {
    return Json::parse(text);
  } catch (const nlohmann::json::exception& e) {  // a parse error (it quotes the bytes it read: shown
    // as \xNN), or a number beyond a double (out_of_range 406)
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

// The whole structure against the schema table (catalogue_validate.cpp), before any data is read:
// all of a version-1 or -2 file; a version-3 index and its links, `index` being the index file
// (links resolved) beside which <catalogue_id>.parts holds the parts. Returns the file's schema
// version; a version-3 index's layout in *layout.
int CheckSchema(const H5::H5File& file, const std::string& path, const std::string& index,
                PartsLayout* layout = nullptr, IndexLinks* links = nullptr) {
  PartsLayout own = LayoutFor(index);
  ValidateCatalogue(file.getId(), path, &own, links);
  const int version = FileVersion(file);
  if (version >= kPartsVersion) RefuseExtPrefix(path);
  if (layout) *layout = own;
  return version;
}

// A version-3 catalogue's committed parts as a reader opens them (SCHEMA.md "What readers
// check"): a link is checked against the naming rule and its part must exist beside the index
// before the part is opened (by its path: HDF5 never resolves the index's links for us), and each
// part is validated the first time it is opened in this process.
struct PartsReader {
  std::string shown;  // the catalogue as named, for messages
  PartsLayout layout;
  mutable std::recursive_mutex mutex;     // a scene part's check opens its frames parts
  mutable std::set<std::string> checked;  // scene parts, and frames parts' frames as "<part>/<key>"
  // Frames parts stay open while the reader lives (there are few), so that following a scene's
  // links to them does not open and read a file of thousands of frames again each time.
  mutable std::map<std::string, H5::H5File> frames_open;

  // A read-only catalogue's index does not change while it is open: the parts its links name are
  // taken from its check at open, and each part file is looked at once. An editor's index does.
  bool cache_links = false;
  IndexLinks opened;  // a read-only index's links as its check at open read them (cache_links only)
  mutable std::set<std::string> files_checked;  // parts CheckPartFile passed (cache_links only)

  PartsReader(std::string s, PartsLayout l) : shown(std::move(s)), layout(std::move(l)) {}

  // frames: `key` is the frame checked (empty: all).
  H5::H5File Open(const std::string& part, bool frames, const std::string& key = "") const {
    const std::string file = layout.PathOf(part);
    std::lock_guard<std::recursive_mutex> lock(mutex);
    const std::string id = frames ? part + "/" + key : part;
    if (frames && frames_open.count(part)) {  // open already: only a frame not checked yet is checked
      H5::H5File f = frames_open.at(part);
      if (!checked.count(id)) {
        ValidateFramesPart(f.getId(), file, key);
        checked.insert(id);
      }
      return f;
    }
    H5::H5File f;
    try {
      f.openFile(file, H5F_ACC_RDONLY);
    } catch (const H5::Exception&) {
      std::error_code ec;
      if (!fs::exists(fs::symlink_status(file, ec)))  // a writer removed it since the index was read
        throw Error(file + ": does not exist (removed since the catalogue " + shown +
                    " was opened? open it again); expected a part of the catalogue (dataset/SCHEMA.md)");
      throw Error(file + ": cannot be opened as HDF5 (truncated or corrupt); expected a part of the catalogue " +
                  shown + " (dataset/SCHEMA.md)");
    }
    if (!checked.count(id)) {
      if (frames) {
        ValidateFramesPart(f.getId(), file, key);
      } else {
        ValidateScenePart(f.getId(), file, layout,
                          [this](const std::string& p, const std::string& k) { Open(p, true, k); });
      }
      checked.insert(id);
    }
    if (frames) frames_open.emplace(part, f);
    return f;
  }
  // The part an index link names (/scenes/<name> or /frames/<name>), checked.
  std::string PartOf(const H5::H5File& index, bool frames, const std::string& name) const {
    std::unique_lock<std::recursive_mutex> lock(mutex, std::defer_lock);
    if (cache_links) lock.lock();
    const std::string group = frames ? "/frames" : "/scenes";
    const std::map<std::string, std::string>& read = frames ? opened.frames : opened.scenes;
    const auto known = cache_links ? read.find(name) : read.end();
    std::string part;
    if (known != read.end()) {
      part = known->second;  // checked against the naming rule when the index was opened
    } else {
      ExternalLinkValue link;
      if (!ReadExternalLink(index.openGroup(group).getId(), name, &link))
        throw Error(shown + ": " + group + "/" + Printable(name) +
                    ": is not an external link; expected a link to a part");
      part = CheckIndexLink(shown, layout, frames, name, link);
    }
    if (!cache_links || !files_checked.count(part)) CheckPartFile(shown, group + "/" + name, layout, part);
    if (cache_links) files_checked.insert(part);  // 3000 frames links name 1 part
    return part;
  }
  H5::Group Scene(const H5::H5File& index, const std::string& name) const {
    return Open(PartOf(index, false, name), false).openGroup("/");
  }
};

// Where scenes are found: /scenes/<name> of the file (versions 1, 2), or the part the index's
// /scenes/<name> names (version 3; `parts` set).
struct SceneSource {
  const H5::H5File& file;
  int version;
  const PartsReader* parts = nullptr;
  // Scenes being rewritten by an editor (version 3): their new part's root, which wins.
  std::function<bool(const std::string&, H5::Group*)> edited;

  H5::Group Scenes() const { return file.openGroup("/scenes"); }
  bool Has(const std::string& name) const { return HasChild(Scenes(), name); }
  H5::Group Scene(const std::string& name) const {
    if (!Has(name)) throw Error("no scene '" + name + "' in the catalogue");
    H5::Group g;
    if (edited && edited(name, &g)) return g;
    return parts ? parts->Scene(file, name) : Scenes().openGroup(name);
  }
};

SceneFrames FramesFor(bool with_frames) { return with_frames ? SceneFrames::kBoth : SceneFrames::kNone; }

SceneRecord ReadSceneGroup(const H5::Group& g, const std::string& name, SceneFrames frames) {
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

SceneRecord ReadScene(const SceneSource& src, const std::string& name, SceneFrames frames) {
  return ReadSceneGroup(src.Scene(name), name, frames);
}

// What SampleInfo and SampleRecord share: the sample's names, angles, ground truth and kind.
template <class Sample>
void ReadSampleIdentity(const H5::Group& sg, const std::string& scene, const std::string& name, int version,
                        bool scene_static, Sample* s) {
  s->scene = scene;
  s->name = name;
  s->rotation_deg = GetAttrDouble(sg, "rotation_deg");
  s->reference_angle_deg = GetAttrDouble(sg, "reference_angle_deg");
  s->gt = ParseGt(GetAttrString(sg, "gt"), "sample " + scene + "/" + name);
  s->kind = ReadKind(sg, version, scene_static, "sample " + scene + "/" + name);
}

// A scene group's samples: rotation samples by angle, then view and pair samples by name.
std::vector<SampleInfo> ReadSceneSamples(const H5::Group& g, const std::string& scene, int version) {
  std::vector<SampleInfo> here;
  if (!HasChild(g, "samples")) return here;
  H5::Group samples = g.openGroup("samples");
  const bool scene_static = GetAttrDouble(g, "static") != 0;
  for (const std::string& name : Children(samples)) {
    H5::Group sg = samples.openGroup(name);
    SampleInfo info;
    ReadSampleIdentity(sg, scene, name, version, scene_static, &info);
    if (HasAttr(sg, "overlap")) info.overlap = GetAttrDouble(sg, "overlap");
    here.push_back(info);
  }
  auto rank = [](SampleKind k) {
    return k == SampleKind::kRotation || k == SampleKind::kPairRotation ? 0 : k == SampleKind::kView ? 1 : 2;
  };
  std::sort(here.begin(), here.end(), [&](const SampleInfo& a, const SampleInfo& b) {
    if (rank(a.kind) != rank(b.kind)) return rank(a.kind) < rank(b.kind);
    if (rank(a.kind) == 0 && a.rotation_deg != b.rotation_deg) return a.rotation_deg < b.rotation_deg;
    return a.name < b.name;
  });
  return here;
}

std::vector<SampleInfo> ListSamples(const SceneSource& src, const std::string& only) {
  std::vector<SampleInfo> out;
  H5::Group scenes = src.Scenes();
  // One scene's samples without listing every scene (verify asks for each scene in turn).
  const std::vector<std::string> names =
      only.empty() ? Children(scenes) : std::vector<std::string>(HasChild(scenes, only) ? 1 : 0, only);
  for (const std::string& scene : names) {
    const std::vector<SampleInfo> here = ReadSceneSamples(src.Scene(scene), scene, src.version);
    out.insert(out.end(), here.begin(), here.end());
  }
  if (!only.empty() && out.empty() && !HasChild(scenes, only)) throw Error("no scene '" + only + "' in the catalogue");
  return out;
}

SampleRecord ReadSample(const SceneSource& src, const std::string& scene, const std::string& name) {
  H5::Group g = src.Scene(scene);
  if (!HasChild(g, "samples") || !HasChild(g.openGroup("samples"), name))
    throw Error("no sample '" + scene + "/" + name + "' in the catalogue");
  H5::Group sg = g.openGroup("samples").openGroup(name);
  SampleRecord s;
  ReadSampleIdentity(sg, scene, name, src.version, GetAttrDouble(g, "static") != 0, &s);
  if (s.kind == SampleKind::kView) ReadViewAttrs(sg, "sample " + scene + "/" + name, &s);
  s.frame = ReadFrame(g.openGroup("samples"), name, ReadIntrinsics(g));
  H5::DataSet mask = OpenDataSetReadOnly(sg, "image_mask");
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
  if (FileVersion(file) >= kFileCatalogueVersion) return;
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
  SetAttrInt(root, "schema_version", kFileCatalogueVersion);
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
namespace {
constexpr const char* kSummaryGroup = "summaries";  // version 3: the index's scene summaries
}  // namespace

struct Catalogue::Impl {
  std::string path;
  H5::H5File file;  // version 3: the index
  int version = 0;
  std::unique_ptr<PartsReader> parts;  // version 3
  // The frames of the scene summaries already read (SCHEMA.md "Scene summaries"), so that
  // StoredFrames after a listing does not parse them again.
  mutable std::map<std::string, std::size_t> summary_frames;
  mutable std::unique_ptr<H5::Group> summaries;  // the index's /summaries, opened when first read
  const H5::Group& Summaries() const {
    if (!summaries) summaries = std::make_unique<H5::Group>(file.openGroup(kSummaryGroup));
    return *summaries;
  }
  SceneSource Source() const { return SceneSource{file, version, parts.get(), nullptr}; }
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
    const std::string index = fs::absolute(ResolveLinks(path)).string();
    PartsLayout layout;
    IndexLinks links;
    impl->version = CheckSchema(impl->file, path, index, &layout, &links);
    if (impl->version >= kPartsVersion) {
      impl->parts = std::make_unique<PartsReader>(path, layout);
      impl->parts->cache_links = true;  // opened read-only: its links do not change
      impl->parts->opened = std::move(links);
    }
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
  return Guard(impl_->path, [&] { return ReadScene(impl_->Source(), name, frames); });
}
std::vector<SampleInfo> Catalogue::Samples(const std::string& scene) const {
  return Guard(impl_->path, [&] { return ListSamples(impl_->Source(), scene); });
}
namespace {
herr_t CountRgb(hid_t, const char* name, const H5O_info_t* info, void* count) {
  const std::string_view n(name);
  if (info->type == H5O_TYPE_DATASET && (n == "rgb" || (n.size() > 4 && n.substr(n.size() - 4) == "/rgb")))
    ++*static_cast<std::size_t*>(count);
  return 0;
}
}  // namespace

namespace {
// -- version 3: a summary of each scene in the index (SCHEMA.md "Scene summaries"), so that `info`
// reads the index alone. Written by the edit that writes the scene's part, in the same commit.

// The rgb datasets a file stores itself (H5Ovisit reports every object once and follows no
// external link): a scene part's own A, B and sample frames.
std::size_t OwnFrames(hid_t file) {
  std::size_t count = 0;
  if (H5Ovisit2(file, H5_INDEX_NAME, H5_ITER_INC, CountRgb, &count, H5O_INFO_BASIC) < 0)
    throw Error("cannot walk the file's objects");
  return count;
}

Json FiniteOrNull(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

// Whether `v` is of a summary_meta type: number (a JSON number, or null: NaN as JSON writes it),
// integer or string.
bool IsListedType(const Json& v, const std::string& type) {
  if (type == "number") return v.is_number() || v.is_null();
  if (type == "integer") return v.is_number_integer();
  return type == "string" && v.is_string();
}
}  // namespace

Json SummaryMetaOf(const Json& meta) {
  Json out = Json::object();
  if (!meta.is_object()) return out;
  for (const auto& [key, fields] : CatalogueSchemaTable()["summary_meta"].items()) {
    const auto it = meta.find(key);
    if (it == meta.end() || !it->is_object()) continue;
    Json kept = Json::object();
    for (const auto& [field, type] : fields.items()) {
      const auto f = it->find(field);
      if (f != it->end() && IsListedType(*f, type.get<std::string>())) kept[field] = *f;
    }
    out[key] = std::move(kept);
  }
  return out;
}

namespace {
// The summary of the scene part `file` (named `part` in the parts directory), as JSON text.
std::string SummaryOf(const H5::H5File& file, const std::string& name, const std::string& part) {
  const H5::Group g = file.openGroup("/");
  const SceneRecord s = ReadSceneGroup(g, name, SceneFrames::kNone);
  const Intrinsics& k = s.a.intrinsics;
  Json j{{"part", part},
         {"width", s.a.width},
         {"height", s.a.height},
         {"intrinsics", {k.fx, k.fy, k.cx, k.cy}},
         {"b_origin", s.b_origin},
         {"gt", ToString(s.gt)},
         {"static", s.is_static},
         {"meta", SummaryMetaOf(s.meta)},
         {"frames", OwnFrames(file.getId())}};
  Json t = Json::array();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) t.push_back(s.T_b_from_a(r, c));
  j["T_b_from_a"] = t;
  Json samples = Json::array();
  for (const SampleInfo& i : ReadSceneSamples(g, name, kPartsVersion))
    samples.push_back({{"name", i.name},
                       {"kind", ToString(i.kind)},
                       {"gt", ToString(i.gt)},
                       {"rotation_deg", FiniteOrNull(i.rotation_deg)},
                       {"reference_angle_deg", FiniteOrNull(i.reference_angle_deg)},
                       {"overlap", FiniteOrNull(i.overlap)}});
  j["samples"] = samples;
  return j.dump();
}

// The fields in which a stored summary differs from one made from its part now, ", "-separated
// ("" when they agree). Both are JSON as SummaryOf writes it, so equal values compare equal.
std::string SummaryDifference(const Json& stored, const Json& made) {
  std::string fields;
  for (const auto& [key, value] : made.items())
    if (!stored.contains(key) || stored[key] != value) fields += (fields.empty() ? "" : ", ") + key;
  return fields;
}
// What verify and upgrade say of a summary `where` that disagrees with its part `file`.
std::string SummaryDisagrees(const std::string& where, const std::string& file, const std::string& fields) {
  return where + " disagrees with its part " + file + " in " + fields +
         " (the part or the summary was changed by other means; `mdreg-dataset upgrade` writes the summary again)";
}

// A summary read back, strictly: every field present with its type and range, nothing else.
SceneSummary ParseSummary(const std::string& text, const std::string& where, const std::string& name) {
  Json parsed = ParseMetaJson(text, where);  // its meta is moved out below, not copied
  const Json& j = parsed;                    // read only through const (operator[] adds no key)
  auto fail = [&](const std::string& field, const std::string& expected) -> Error {
    return Error(where + ": " + field + ": expected " + expected + " (dataset/SCHEMA.md \"Scene summaries\")");
  };
  static const std::set<std::string> kFields = {"part",   "width", "height", "intrinsics", "b_origin", "gt",
                                                "static", "meta",  "frames", "T_b_from_a", "samples"};
  if (!j.is_object()) throw fail("the summary", "a JSON object");
  for (const auto& [key, _] : j.items())
    if (!kFields.count(key)) throw fail(Printable(key), "only the fields of a summary");
  for (const std::string& key : kFields)
    if (!j.contains(key)) throw fail(key, "the field to be present");
  auto text_of = [&](const Json& v, const std::string& field) {
    if (!v.is_string()) throw fail(field, "a string");
    return v.get<std::string>();
  };
  auto number = [&](const Json& v, const std::string& field) {
    if (v.is_null()) return std::numeric_limits<double>::quiet_NaN();
    if (!v.is_number()) throw fail(field, "a number or null");
    return v.get<double>();
  };
  auto integer = [&](const char* field, long long lo, long long hi) {
    const Json& v = j[field];
    if (!v.is_number_integer() || v.get<long long>() < lo || v.get<long long>() > hi)
      throw fail(field, "an integer in " + std::to_string(lo) + ".." + std::to_string(hi));
    return v.get<long long>();
  };
  SceneSummary out;
  SceneRecord& s = out.scene;
  s.name = name;
  out.part = text_of(j["part"], "part");
  s.a.width = s.b.width = static_cast<int>(integer("width", 1, static_cast<long long>(kMaxFrameWidth)));
  s.a.height = s.b.height = static_cast<int>(integer("height", 1, static_cast<long long>(kMaxFrameHeight)));
  if (!j["intrinsics"].is_array() || j["intrinsics"].size() != 4) throw fail("intrinsics", "[fx, fy, cx, cy]");
  Intrinsics& k = s.a.intrinsics;
  k.fx = number(j["intrinsics"][0], "intrinsics"), k.fy = number(j["intrinsics"][1], "intrinsics");
  k.cx = number(j["intrinsics"][2], "intrinsics"), k.cy = number(j["intrinsics"][3], "intrinsics");
  s.b.intrinsics = k;
  s.b_origin = text_of(j["b_origin"], "b_origin");
  if (s.b_origin != "captured" && s.b_origin != "synthesized") throw fail("b_origin", "captured | synthesized");
  s.gt = ParseGt(text_of(j["gt"], "gt"), where + ": gt");
  if (!j["static"].is_boolean()) throw fail("static", "true or false");
  s.is_static = j["static"].get<bool>();
  // The fields of the scene's meta that summary_meta names, of its types, nothing else (a summary
  // written before it holds the whole meta).
  const Json& listed = CatalogueSchemaTable()["summary_meta"];
  auto bad_meta = [&] {
    return fail("meta", "an object of the scene's meta fields " + listed.dump() +
                            " only, of those types (a summary of an earlier mdreg holds the whole meta: "
                            "`mdreg-dataset upgrade` writes it again)");
  };
  if (!j["meta"].is_object() || SummaryMetaOf(j["meta"]) != j["meta"]) throw bad_meta();  // what a writer keeps
  s.meta = std::move(parsed.at("meta"));
  if (!j["T_b_from_a"].is_array() || j["T_b_from_a"].size() != 16) throw fail("T_b_from_a", "16 numbers, row-major");
  for (int i = 0; i < 16; ++i) s.T_b_from_a(i / 4, i % 4) = number(j["T_b_from_a"][i], "T_b_from_a");
  if (!j["samples"].is_array()) throw fail("samples", "an array");
  for (const Json& e : j["samples"]) {
    if (!e.is_object() || e.size() != 6) throw fail("samples", "objects of name, kind, gt and three numbers");
    SampleInfo i;
    i.scene = name;
    i.name = text_of(e.value("name", Json()), "samples name");
    if (i.name.empty() || i.name.find('/') != std::string::npos || i.name[0] == '.')
      throw fail("samples name", "a sample name (no '/', not starting with '.')");
    try {
      i.kind = ParseSampleKind(text_of(e.value("kind", Json()), "samples kind"));
    } catch (const Error& err) {
      throw fail("samples kind", err.what());
    }
    i.gt = ParseGt(text_of(e.value("gt", Json()), "samples gt"), where + ": samples gt");
    for (const char* f : {"rotation_deg", "reference_angle_deg", "overlap"})
      if (!e.contains(f)) throw fail(std::string("samples ") + f, "a number or null");
    i.rotation_deg = number(e["rotation_deg"], "samples rotation_deg");
    i.reference_angle_deg = number(e["reference_angle_deg"], "samples reference_angle_deg");
    i.overlap = number(e["overlap"], "samples overlap");
    out.samples.push_back(i);
  }
  out.frames = static_cast<std::size_t>(integer("frames", 0, 2 + static_cast<long long>(out.samples.size())));
  return out;
}
}  // namespace

bool Catalogue::Summary(const std::string& name, SceneSummary* out) const {
  return Guard(impl_->path, [&] {
    if (!impl_->parts) return false;
    // The summaries the index's check found (a read-only index does not change while it is open).
    if (!impl_->parts->opened.summaries.count(name)) return false;
    const std::string where = "/" + std::string(kSummaryGroup) + "/" + Printable(name);
    SceneSummary s = ParseSummary(ReadTextDataset(impl_->Summaries(), name), where, name);
    // A summary of another part than the one the index names (an index edited by other means) is
    // not this scene's: the part is read instead.
    if (s.part != impl_->parts->PartOf(impl_->file, false, name)) return false;
    impl_->summary_frames[name] = s.frames;
    *out = std::move(s);
    return true;
  });
}

std::string Catalogue::SummaryMismatch(const std::string& name) const {
  return Guard(impl_->path, [&] {
    if (!impl_->parts || !impl_->parts->opened.summaries.count(name)) return std::string();
    const std::string where = "/" + std::string(kSummaryGroup) + "/" + Printable(name);
    const std::string text = ReadTextDataset(impl_->Summaries(), name);
    const SceneSummary checked = ParseSummary(text, where, name);  // strict: refused as info refuses it
    const std::string part = impl_->parts->PartOf(impl_->file, false, name);
    if (checked.part != part) return std::string();  // not in use: info reads the part
    const std::string fields =
        SummaryDifference(Json::parse(text), Json::parse(SummaryOf(impl_->parts->Open(part, false), name, part)));
    return fields.empty() ? fields : SummaryDisagrees(where, impl_->parts->layout.PathOf(part), fields);
  });
}

std::size_t Catalogue::StoredFrames() const {
  return Guard(impl_->path, [&] {
    // H5Ovisit reports every object once, under one of its names, and follows no external link.
    auto visit = [](const H5::H5File& f, std::size_t* count) {
      if (H5Ovisit2(f.getId(), H5_INDEX_NAME, H5_ITER_INC, CountRgb, count, H5O_INFO_BASIC) < 0)
        throw Error("cannot walk the file's objects");
    };
    std::size_t count = 0;
    if (!impl_->parts) {
      visit(impl_->file, &count);
      return count;
    }
    // Version 3: the frames parts' frames (each once) and the frames scenes store themselves.
    const H5::Group root = impl_->file.openGroup("/");
    if (HasChild(root, kFramesGroup)) count += Children(root.openGroup(kFramesGroup)).size();
    for (const std::string& name : Children(root.openGroup("scenes"))) {
      SceneSummary summary;
      const auto known = impl_->summary_frames.find(name);
      if (known != impl_->summary_frames.end())
        count += known->second;
      else if (Summary(name, &summary))
        count += summary.frames;
      else
        visit(impl_->parts->Open(impl_->parts->PartOf(impl_->file, false, name), false), &count);
    }
    return count;
  });
}
std::uintmax_t Catalogue::StoredBytes() const {
  return Guard(impl_->path, [&] {
    std::uintmax_t bytes = fs::file_size(impl_->path);
    if (!impl_->parts) return bytes;
    std::set<std::string> named;  // a frames part holds many frames
    const H5::Group root = impl_->file.openGroup("/");
    for (const char* group : {"scenes", kFramesGroup})
      if (HasChild(root, group))
        for (const std::string& name : Children(root.openGroup(group)))
          named.insert(impl_->parts->PartOf(impl_->file, std::string(group) == kFramesGroup, name));
    for (const std::string& part : named) bytes += fs::file_size(impl_->parts->layout.PathOf(part));
    return bytes;
  });
}
std::string Catalogue::PartsDirectory() const { return impl_->parts ? impl_->parts->layout.dir : std::string(); }
SampleRecord Catalogue::LoadSample(const std::string& scene, const std::string& name) const {
  return Guard(impl_->path, [&] { return ReadSample(impl_->Source(), scene, name); });
}
SampleRecord Catalogue::LoadSample(const std::string& id) const {
  const auto slash = id.find('/');
  if (slash == std::string::npos) throw Error("sample id '" + id + "' is not of the form SCENE/SAMPLE");
  return LoadSample(id.substr(0, slash), id.substr(slash + 1));
}

// ---------------------------------------------------------------------------------------------
namespace {
// Objects left open make H5Fclose fail instead of silently deferring the real close.
H5::FileAccPropList EditorAccess() {
  H5::FileAccPropList fapl;
  // Oldest format that holds our layout, so that any HDF5 >= 1.8 (and h5py) reads it.
  fapl.setLibverBounds(H5F_LIBVER_EARLIEST, H5F_LIBVER_V18);
  fapl.setFcloseDegree(H5F_CLOSE_SEMI);
  return fapl;
}

// A file an edit writes under a temporary name beside its target; Commit renames it into place.
struct EditFile {
  std::string tmp, target;
  // Owned. After a failed close (CloseH5Checked) the wrapper is deliberately leaked: its id is
  // dead, and closing it again would crash.
  std::unique_ptr<H5::H5File> file;

  // Closes the file exactly once; throws if HDF5 could not flush or close it (a full disk).
  void Close() {
    if (!file) return;
    const hid_t id = file->getId();
    H5::H5File* wrapper = file.release();
    CloseH5Checked(id, tmp);  // the wrapper's id is now invalid, so deleting it closes nothing
    delete wrapper;
  }
  void Discard() noexcept {
    try {
      Close();
    } catch (...) {
    }
    std::error_code ec;
    if (!tmp.empty()) fs::remove(tmp, ec);
  }
  // fsync and rename over the target.
  void Install() {
    FsyncPath(tmp);
    std::error_code ec;
    fs::rename(tmp, target, ec);
    if (ec) throw Error("cannot rename " + tmp + " to " + target + ": " + ec.message());
    tmp.clear();
  }
};

// The schema version a new catalogue gets: 3 (parts), or 2 (one file) when MDREG_CATALOGUE_VERSION=2.
int NewCatalogueVersion() {
  const char* v = std::getenv("MDREG_CATALOGUE_VERSION");
  if (!v || !*v || std::string(v) == "3") return kCatalogueVersion;
  if (std::string(v) == "2") return kFileCatalogueVersion;
  throw Error("MDREG_CATALOGUE_VERSION is '" + Printable(v) + "'; expected 2 (one file) or 3 (index and parts)");
}

void WriteNewRoot(H5::H5File& file, int version) {
  H5::Group root = file.openGroup("/");
  SetAttr(root, "schema", std::string(kCatalogueSchema));
  SetAttrInt(root, "schema_version", version);
  SetAttr(root, "created_utc", NowUtc());
  SetAttr(root, "catalogue_id", RandomId());
  SetAttr(root, "conventions",
          std::string("see dataset/SCHEMA.md: camera x right, y down, z forward; "
                      "H maps A pixels to sample pixels; angles in degrees"));
  file.createGroup("/scenes");
}

// Every root attribute of `from` (but schema_version) copied to `to`, whatever its type.
void CopyRootAttributes(const H5::H5File& from, H5::H5File& to) {
  const hid_t src = H5Gopen2(from.getId(), "/", H5P_DEFAULT), dst = H5Gopen2(to.getId(), "/", H5P_DEFAULT);
  H5O_info_t info;
  if (src < 0 || dst < 0 || H5Oget_info(src, &info) < 0) throw Error("cannot read the root attributes");
  for (hsize_t i = 0; i < info.num_attrs; ++i) {
    const hid_t a = H5Aopen_by_idx(src, ".", H5_INDEX_NAME, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT);
    const ssize_t n = H5Aget_name(a, 0, nullptr);
    std::string name(n > 0 ? static_cast<std::size_t>(n) : 0, '\0');
    if (n > 0) H5Aget_name(a, name.size() + 1, name.data());
    const hid_t type = H5Aget_type(a), space = H5Aget_space(a);
    const hssize_t count = H5Sget_simple_extent_npoints(space);
    std::vector<unsigned char> buf(H5Tget_size(type) * static_cast<std::size_t>(std::max<hssize_t>(count, 1)));
    bool ok = H5Aread(a, type, buf.data()) >= 0;  // sizes were checked when the file was validated
    if (ok && name != "schema_version") {
      if (H5Aexists(dst, name.c_str()) > 0) H5Adelete(dst, name.c_str());
      const hid_t b = H5Acreate2(dst, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
      ok = b >= 0 && H5Awrite(b, type, buf.data()) >= 0;
      if (b >= 0) H5Aclose(b);
    }
    if (H5Tdetect_class(type, H5T_VLEN) > 0 || H5Tis_variable_str(type) > 0)
      H5Dvlen_reclaim(type, space, H5P_DEFAULT, buf.data());
    H5Sclose(space);
    H5Tclose(type);
    H5Aclose(a);
    if (!ok) throw Error("cannot copy the root attribute '" + Printable(name) + "'");
  }
  H5Gclose(src);
  H5Gclose(dst);
}
}  // namespace

// The part files a valid version-3 index names (its links were checked when it was validated).
std::set<std::string> IndexParts(const H5::H5File& index, const std::string& shown, const PartsLayout& layout) {
  std::set<std::string> named;
  const H5::Group root = index.openGroup("/");
  for (const char* group : {"scenes", kFramesGroup}) {
    if (!HasChild(root, group)) continue;
    const H5::Group g = root.openGroup(group);
    const bool frames = std::string(group) == kFramesGroup;
    for (const std::string& name : Children(g)) {
      ExternalLinkValue link;
      if (!ReadExternalLink(g.getId(), name, &link))
        throw Error(shown + ": /" + group + "/" + Printable(name) +
                    ": is not an external link; expected a link to a part");
      named.insert(CheckIndexLink(shown, layout, frames, name, link));
    }
  }
  return named;
}

// A writer's own file beside a catalogue: a temporary copy (`.<name>.tmp-<pid>-<n>`, TempNameBeside)
// or a lock (`.<name>.lock`, `.<id>.parts.lock`). Neither is an index anyone committed.
bool IsWriterFile(const std::string& name) {
  return (name.size() > 5 && name[0] == '.' && name.compare(name.size() - 5, 5, ".lock") == 0) || IsTempName(name);
}

// What the indices of a catalogue_id in its directory name (SCHEMA.md "Parts": copies of an index
// share its parts).
struct NamedParts {
  std::set<std::string> parts;
  std::size_t indices = 0;  // valid indices of the id found (they may name no part: an empty catalogue)
  // Files that may be an index of the id but could not be read or checked (held open for writing,
  // unreadable, a failed stat, invalid): what they name is unknown, so no orphan may be removed.
  std::vector<std::string> unknown;
};

// Each regular file in the directory (hidden ones too, but not writers' temporary and lock files)
// is looked at once: an HDF5 file whose root attributes say it is a catalogue of the layout's id is
// validated as a version-3 index (index only: its attributes and links; a file of an earlier
// version names nothing and is not read further) and its parts collected. Fail closed: a file that
// cannot be opened, whose attributes cannot be checked, or that claims the id but does not
// validate goes to `unknown`. Cost: the directory's file count.
// `except`: an index whose parts the caller has (not read again).
NamedParts PartsNamedInDirectory(const PartsLayout& layout, const std::string& except = "") {
  NamedParts named;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(layout.base, ec)) {
    const std::string name = entry.path().filename().string();
    const std::string file = entry.path().string();
    if (name.empty() || IsWriterFile(name)) continue;
    std::error_code e2;
    const fs::file_status st = entry.symlink_status(e2);
    if (e2) {
      named.unknown.push_back(file + " (cannot be examined: " + e2.message() + ")");
      continue;
    }
    // A link's parts are beside its target; directories (the parts directories) are no index.
    if (!fs::is_regular_file(st)) continue;
    if (!except.empty()) {
      const bool same = fs::equivalent(entry.path(), except, e2);
      if (e2) {
        named.unknown.push_back(file + " (cannot be examined: " + e2.message() + ")");
        continue;
      }
      if (same) continue;
    }
    try {
      if (!H5::H5File::isHdf5(file)) continue;
      const H5::H5File f(file, H5F_ACC_RDONLY);
      if (!ClaimsCatalogueId(f.getId(), file, layout.id)) continue;
      std::string id;
      if (!ValidIndexId(f.getId(), file, fs::absolute(file).string(), &id)) continue;  // an earlier version
      if (id != layout.id) continue;
      const std::set<std::string> parts = IndexParts(f, file, layout);
      named.parts.insert(parts.begin(), parts.end());
      ++named.indices;
    } catch (const H5::Exception& e) {
      named.unknown.push_back(file + " (cannot be read: " + e.getDetailMsg() + ")");
    } catch (const Error& e) {
      named.unknown.push_back(file + " (" + e.what() + ")");
    }
  }
  if (ec) throw Error(layout.base + ": cannot list the directory of the catalogue: " + ec.message());
  return named;
}

// Says on stderr which files stopped the removal of orphan parts.
void WarnUnknownIndices(const std::string& shown, const std::string& dir, const std::vector<std::string>& unknown) {
  std::cerr << "warning: " << shown << ": no orphan parts were removed from " << dir
            << ": what these files beside it name is unknown, and they may be indices of the same "
               "catalogue_id:\n";
  for (const std::string& f : unknown) std::cerr << "  " << f << "\n";
}

// The parts directory's high-water mark (SCHEMA.md "Parts"): every generation below it may have been
// named by a committed index, including one since removed, so none is used again. A decimal number
// in `.next-part`, written under the parts lock; missing: 0.
constexpr const char* kHighWater = ".next-part";
constexpr long long kMaxGeneration = 999999999999999LL;  // ParsePartName's 15 digits

long long ReadHighWater(const std::string& dir) {
  const std::string file = dir + "/" + kHighWater;
  std::error_code ec;
  const fs::file_status st = fs::symlink_status(file, ec);
  if (st.type() == fs::file_type::not_found) return 0;
  const std::string form = "a regular file holding one decimal generation number (dataset/SCHEMA.md \"Parts\")";
  if (ec || !fs::is_regular_file(st)) throw Error(file + ": is not a regular file; expected " + form);
  const auto size = fs::file_size(file, ec);
  if (ec || size == 0 || size > 16) throw Error(file + ": holds " + std::to_string(size) + " bytes; expected " + form);
  std::string text(size, '\0');
  std::ifstream in(file, std::ios::binary);
  if (!in.read(text.data(), static_cast<std::streamsize>(size))) throw Error(file + ": cannot be read");
  if (text.back() == '\n') text.pop_back();
  if (text.empty() || text.size() > 15 ||
      !std::all_of(text.begin(), text.end(), [](char c) { return c >= '0' && c <= '9'; }))
    throw Error(file + ": is '" + Printable(text) + "'; expected " + form);
  return std::stoll(text);
}

// Raises the high-water mark to `next` (never lowers it), written atomically (AtomicWriteText:
// temporary name, fsync, rename, fsync of the directory).
void RaiseHighWater(const std::string& dir, long long next) {
  if (next <= ReadHighWater(dir)) return;
  if (next > kMaxGeneration) throw Error(dir + ": the part generations are exhausted");
  AtomicWriteText(dir + "/" + kHighWater, std::to_string(next) + "\n");
}

// Removes (remove: false, only looks) the files of `dir` of the part form and writers' temporary
// names that `named` does not hold (regular files only; anything else is left alone). Returns the
// newest generation a part file there had (0: none).
long long RemoveUnnamedParts(const std::string& dir, const std::set<std::string>& named, const std::string& shown,
                             bool remove = true) {
  long long newest = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    const std::string file = entry.path().filename().string();
    std::string stem;
    long long generation = 0;
    const bool part = ParsePartName(file, &stem, &generation);
    if (part) newest = std::max(newest, generation);
    const bool temp = IsTempName(file);
    std::error_code e2;
    if (remove && (part || temp) && !named.count(file) && entry.is_regular_file(e2) && !entry.is_symlink(e2))
      fs::remove(entry.path(), e2);
  }
  if (ec) throw Error(shown + ": cannot list the parts directory " + dir + ": " + ec.message());
  return newest;
}

// A first edit (a new catalogue) marks its parts directory with the index's file name until it
// has committed: a kill -9 before that leaves a directory no index names, under an id nobody
// knows, and the next first edit of that name (or `mdreg-dataset remove` of it) removes it.
constexpr const char* kFirstEditMarker = ".first-edit";

// Removes the temporary copies of `target` (TempNameBeside's `.<name>.tmp-<pid>-<n>`, regular files
// that are HDF5 files) that killed writers left beside it. Called under the target's lock, once the
// target is known to be a catalogue or to be absent: every catalogue writer holds that lock from
// before its temporary file exists until after it is renamed or removed, so any such file there
// now is a dead writer's. Returns how many were removed; what cannot be removed is warned about.
std::size_t RemoveStaleTemps(const std::string& target) {
  const fs::path t(target);
  const std::string own = t.filename().string();
  const fs::path dir = t.has_parent_path() ? t.parent_path() : fs::path(".");
  std::size_t removed = 0;
  std::error_code ec;
  for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    std::error_code e2;
    if (!IsTempName(it->path().filename().string(), own) || !fs::is_regular_file(it->symlink_status(e2)) || e2)
      continue;
    // Only HDF5 files: another program's temporary of the same name (a PCD, JSON) is not ours.
    bool hdf5 = false;
    try {
      hdf5 = H5::H5File::isHdf5(it->path().string());
    } catch (const H5::Exception&) {
    }
    if (!hdf5) continue;
    if (fs::remove(it->path(), e2) && !e2)
      ++removed;
    else
      std::cerr << "warning: " << target << ": cannot remove a killed writer's temporary file " << it->path().string()
                << (e2 ? ": " + e2.message() : std::string()) << "\n";
  }
  if (ec)
    std::cerr << "warning: " << target << ": cannot list " << dir.string()
              << " for killed writers' temporary files: " << ec.message() << "\n";
  return removed;
}

// The parts directory of a first edit that never committed, removed with its lock file when
// nothing but its marker and high-water mark is left in it; the marker goes only with the
// directory, so one that keeps a file stays marked for the next cleaning. Never throws.
bool RemoveFirstEditDir(const PartsLayout& layout) noexcept {
  std::error_code ec;
  for (auto it = fs::directory_iterator(layout.dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec))
    if (it->path().filename() != kFirstEditMarker && it->path().filename() != kHighWater) return false;
  if (ec) return false;
  fs::remove(layout.dir + "/" + kHighWater, ec);  // the id was never committed
  fs::remove(layout.dir + "/" + kFirstEditMarker, ec);
  if (!fs::remove(layout.dir, ec) || ec) return false;
  fs::remove(PartsLockPath(layout.base, layout.id), ec);  // no other writer can want the id
  return true;
}

// Removes the parts directories beside `index` (absolute) that a killed first edit of it left: the
// marker names the index's file name, nobody holds the parts lock, and no file beside it names a
// part or may be an index of that id (PartsNamedInDirectory). Only part-form and temporary files,
// the marker and then the empty directory and its lock file go. Returns how many were removed.
std::size_t RemoveAbandonedFirstEdits(const std::string& index) {
  const PartsLayout beside = LayoutFor(index);
  const std::string name = fs::path(index).filename().string();
  const std::string suffix = PartsLayout::PartsDirName("");
  std::vector<std::string> ids;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(beside.base, ec)) {
    const std::string n = entry.path().filename().string();
    std::error_code e2;
    if (n.size() <= suffix.size() || n.compare(n.size() - suffix.size(), suffix.size(), suffix) != 0 ||
        !fs::is_directory(entry.symlink_status(e2)) || e2)
      continue;
    const std::string id = n.substr(0, n.size() - suffix.size());
    if (IsPartsId(id)) ids.push_back(id);
  }
  std::size_t removed = 0;
  for (const std::string& id : ids) {
    PartsLayout layout = beside;
    layout.SetId(id);
    const std::string marker = layout.dir + "/" + kFirstEditMarker;
    std::error_code e2;
    const fs::file_status st = fs::symlink_status(marker, e2);
    if (e2 || !fs::is_regular_file(st) || fs::file_size(marker, e2) != name.size() || e2) continue;
    std::string text(name.size(), '\0');
    {
      std::ifstream in(marker, std::ios::binary);
      if (!in.read(text.data(), static_cast<std::streamsize>(text.size())) || text != name) continue;
    }
    try {
      const std::string lock_path = PartsLockPath(beside.base, id);
      const FileLock lock(lock_path, 0, "catalogue " + index + " (parts " + layout.DirName() + ")");
      const NamedParts named = PartsNamedInDirectory(layout);
      if (!named.parts.empty() || !named.unknown.empty() || named.indices) continue;
      RemoveUnnamedParts(layout.dir, {}, index);
      if (RemoveFirstEditDir(layout)) ++removed;  // its lock file too: held here, released after
    } catch (const Error&) {                      // held by a writer, or unreadable: left alone
    }
  }
  return removed;
}

struct CatalogueEditor::Impl {
  std::string path;    // as given (may be a symbolic link)
  std::string target;  // the file the links name: this is what is replaced
  std::unique_ptr<FileLock> lock;
  std::unique_ptr<FileLock> parts_lock;  // version 3: per parts directory (copies of the index share it)
  EditFile main;                         // a copy of the catalogue (versions 1, 2) or of its index (version 3)
  bool committed = false;
  int version = kCatalogueVersion;  // of the edited file (a version-1 file is edited as version 2)

  // Version 3 (SCHEMA.md "Edits in O(edit)"): only the parts this edit changes are written, as
  // new files under new generations; the index is rewritten and renamed into place last.
  std::unique_ptr<PartsReader> parts;  // the committed parts
  long long next_generation = 1;
  // Scene -> its new part (a copy, or a new scene). At most kOpenParts of them are open at once
  // (an import writes thousands): the others are closed, checked, and opened again when used.
  static constexpr std::size_t kOpenParts = 8;
  mutable std::map<std::string, EditFile> scene_parts;
  mutable std::list<std::string> open_parts;              // most recently used first
  std::optional<EditFile> frames_part;                    // the frames this edit stores
  std::string frames_part_name;                           // its file name
  std::map<std::string, std::pair<int, int>> new_frames;  // key -> width, height (in frames_part)
  std::vector<std::string> installed;                     // parts renamed into place by a Commit that then failed
  bool first_edit = false;  // this edit creates the catalogue (and its parts directory, marked)

  H5::H5File& File() const {
    if (!main.file) throw Error(path + ": the catalogue edit was already committed or failed");
    return *main.file;
  }
  bool Parts() const { return version >= kPartsVersion; }

  SceneSource Source() const {
    SceneSource src{File(), version, parts.get(), nullptr};
    if (Parts())
      src.edited = [this](const std::string& name, H5::Group* g) {
        if (!scene_parts.count(name)) return false;
        *g = Use(name).openGroup("/");
        return true;
      };
    return src;
  }

  // The scene's new part, open (again) for writing; the least recently used beyond kOpenParts closed.
  H5::H5File& Use(const std::string& name) const {
    EditFile& e = scene_parts.at(name);
    if (!e.file)
      e.file = std::make_unique<H5::H5File>(e.tmp, H5F_ACC_RDWR, H5::FileCreatPropList::DEFAULT, EditorAccess());
    open_parts.remove(name);
    open_parts.push_front(name);
    while (open_parts.size() > kOpenParts) {
      scene_parts.at(open_parts.back()).Close();
      open_parts.pop_back();
    }
    return *e.file;
  }

  // A new part file of this edit, created empty (or as a copy of `copy_of`) under a temporary name.
  EditFile NewPart(const std::string& stem, std::string* name, const std::string& copy_of = "") {
    *name = PartName(stem, next_generation++);
    EditFile e;
    e.target = parts->layout.PathOf(*name);
    e.tmp = TempNameBeside(e.target);
    if (copy_of.empty()) {
      e.file = std::make_unique<H5::H5File>(e.tmp, H5F_ACC_TRUNC, H5::FileCreatPropList::DEFAULT, EditorAccess());
      return e;
    }
    std::error_code ec;
    fs::copy_file(copy_of, e.tmp, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      fs::remove(e.tmp, ec);
      throw Error(path + ": cannot copy the part " + copy_of + " to " + e.tmp + ": " + ec.message());
    }
    e.file = std::make_unique<H5::H5File>(e.tmp, H5F_ACC_RDWR, H5::FileCreatPropList::DEFAULT, EditorAccess());
    return e;
  }
  // The index's /scenes/<name> (frames: /frames/<name>) made to name `part`.
  void LinkPart(bool frames, const std::string& name, const std::string& part) {
    H5::Group root = File().openGroup("/");
    const char* group = frames ? kFramesGroup : "scenes";
    H5::Group g = HasChild(root, group) ? root.openGroup(group) : root.createGroup(group);
    if (HasChild(g, name)) g.unlink(name);
    const std::string file = parts->layout.DirName() + "/" + part;
    const std::string object = frames ? "/" + name : std::string("/");
    if (H5Lcreate_external(file.c_str(), object.c_str(), g.getId(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
      throw Error("cannot link " + std::string(group) + "/" + name + " to " + file);
  }
  // The scene's group to write into: version 3, its part of this edit, a copy of its committed
  // part made on first use (that scene's size, not the catalogue's).
  H5::Group SceneForWrite(const std::string& name) {
    if (!HasChild(File().openGroup("/scenes"), name)) throw Error("no scene '" + name + "' in the catalogue");
    if (!Parts()) return File().openGroup("/scenes").openGroup(name);
    auto it = scene_parts.find(name);
    if (it == scene_parts.end()) {
      const std::string old = parts->PartOf(File(), false, name);
      parts->Open(old, false);  // validated before it is copied
      std::string part;
      it = scene_parts.emplace(name, NewPart(name, &part, parts->layout.PathOf(old))).first;
      LinkPart(false, name, part);
    }
    return Use(name).openGroup("/");
  }

  // Stores `f` as frame `key` unless the catalogue holds it (then its size must be the scene's),
  // and links the scene's `name` (A or B) to it: version 3, an external link to its frames part.
  void StoreFrame(H5::Group& scene, const std::string& name, const std::string& key, const Frame& f,
                  const std::string& where) {
    if (!Parts()) return StoreSharedFrame(File(), scene, name, key, f, where);
    CheckPlainName(key, "frame key");
    const H5::Group root = File().openGroup("/");
    std::string part;
    long long w = f.width, h = f.height;
    if (new_frames.count(key)) {
      part = frames_part_name;
      w = new_frames[key].first, h = new_frames[key].second;
    } else if (HasChild(root, kFramesGroup) && HasChild(root.openGroup(kFramesGroup), key)) {
      part = parts->PartOf(File(), true, key);
      const H5::Group g = parts->Open(part, true, key).openGroup(key);
      w = static_cast<long long>(GetAttrDouble(g, "width"));
      h = static_cast<long long>(GetAttrDouble(g, "height"));
    } else {
      f.Check(where);
      if (!frames_part) frames_part = NewPart("frames", &frames_part_name);
      part = frames_part_name;
      H5::Group froot = frames_part->file->openGroup("/");
      WriteFrame(froot, key, f);
      H5::Group g = froot.openGroup(key);
      SetAttrInt(g, "width", f.width);
      SetAttrInt(g, "height", f.height);
      new_frames[key] = {f.width, f.height};
      LinkPart(true, key, part);
    }
    if (w != f.width || h != f.height)
      throw Error(where + ": stored frame /frames/" + key + " is " + std::to_string(w) + "x" + std::to_string(h) +
                  ", the scene " + std::to_string(f.width) + "x" + std::to_string(f.height));
    const std::string object = "/" + key;
    if (H5Lcreate_external(part.c_str(), object.c_str(), scene.getId(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
      throw Error("cannot link " + name + " to " + part + ":" + object);
  }

  // Part files in the parts directory that no index of this catalogue_id in the directory names
  // (a killed or failed writer's, and parts later edits replaced; copies of the index keep theirs),
  // removed under the parts lock; other files are left alone.
  void RemoveOrphans(const H5::H5File& index) {
    std::set<std::string> named = IndexParts(index, path, parts->layout);
    const NamedParts others = PartsNamedInDirectory(parts->layout, target);
    named.insert(others.parts.begin(), others.parts.end());
    if (!others.unknown.empty()) WarnUnknownIndices(path, parts->layout.dir, others.unknown);
    const long long newest = RemoveUnnamedParts(parts->layout.dir, named, path, others.unknown.empty());
    // A generation a file ever had is not used again.
    const H5::Group r = index.openGroup("/");
    const long long recorded = HasAttr(r, "next_part") ? static_cast<long long>(GetAttrDouble(r, "next_part")) : 1;
    next_generation = std::max({recorded, newest + 1, ReadHighWater(parts->layout.dir)});
  }

  // The parts directory beside the index: a directory of its own (a link to one is refused).
  // Also takes the parts lock (after the index's own: one order for every writer).
  void PreparePartsDir(const std::string& shown, double lock_timeout_s, bool first = false) {
    parts_lock = std::make_unique<FileLock>(PartsLockPath(parts->layout.base, parts->layout.id), lock_timeout_s,
                                            "catalogue " + shown + " (parts " + parts->layout.DirName() + ")");
    const std::string& dir = parts->layout.dir;
    std::error_code ec;
    const fs::file_status st = fs::symlink_status(dir, ec);
    if (fs::is_symlink(st) || (fs::exists(st) && !fs::is_directory(st)))
      throw Error(shown + ": " + dir + " exists and is not a directory; expected the catalogue's parts directory");
    if (!fs::exists(st)) {
      fs::create_directory(dir, ec);
      if (ec) throw Error(shown + ": cannot create the parts directory " + dir + ": " + ec.message());
      first_edit = first;
      if (first) {
        WriteFileChecked(dir + "/" + kFirstEditMarker, fs::path(target).filename().string());
      }
      FsyncPath(fs::path(dir).parent_path().string());
    }
    if (::access(dir.c_str(), W_OK) != 0) throw Error(shown + ": the parts directory " + dir + " is not writable");
  }

  void Discard() noexcept {
    main.Discard();
    for (auto& [name, part] : scene_parts) part.Discard();
    if (frames_part) frames_part->Discard();
    std::error_code ec;
    for (const std::string& f : installed) fs::remove(f, ec);  // named by no index
    // A failed first edit leaves nothing but the index's lock file: its id was never committed.
    if (first_edit && parts) RemoveFirstEditDir(parts->layout);
  }
};

CatalogueEditor::CatalogueEditor(const std::string& path, double lock_timeout_s)
    : CatalogueEditor(path, lock_timeout_s, false) {}

CatalogueEditor::CatalogueEditor(const std::string& path, double lock_timeout_s, bool upgrade)
    : impl_(std::make_unique<Impl>()) {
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
  if (upgrade && !fs::exists(target)) throw Error(shown + ": no such catalogue file");
  const std::string index = fs::absolute(target).string();
  impl_->main.target = target;
  impl_->main.tmp = TempNameBeside(target);
  try {
    Guard(path, [&] {
      const bool exists = fs::exists(target);
      int old_version = 0;
      if (exists) {
        // Validate before copying so that a foreign file is refused, not overwritten.
        if (!H5::H5File::isHdf5(target)) throw Error(shown + ": exists and is not an HDF5 catalogue");
        H5::H5File check(target, H5F_ACC_RDONLY);
        PartsLayout layout;
        old_version = CheckSchema(check, path, index, &layout);
        if (old_version >= kPartsVersion) {
          impl_->parts = std::make_unique<PartsReader>(path, layout);
          impl_->PreparePartsDir(shown, lock_timeout_s);
          impl_->RemoveOrphans(check);
        }
      }
      // Known now to be a catalogue (or absent): a killed writer's copy of the index, or of the
      // whole version-2 file, is removed.
      RemoveStaleTemps(target);
      impl_->version = exists && !upgrade ? std::max(old_version, kFileCatalogueVersion) : NewCatalogueVersion();
      if (upgrade) impl_->version = kCatalogueVersion;
      if (exists && !upgrade) {
        std::error_code ec;
        fs::copy_file(target, impl_->main.tmp, fs::copy_options::overwrite_existing, ec);
        if (ec) throw Error(shown + ": cannot copy the catalogue to " + impl_->main.tmp + ": " + ec.message());
        impl_->main.file =
            std::make_unique<H5::H5File>(impl_->main.tmp, H5F_ACC_RDWR, H5::FileCreatPropList::DEFAULT, EditorAccess());
        if (!impl_->Parts()) UpgradeToCurrentVersion(*impl_->main.file);
        return 0;
      }
      // A new catalogue, or (upgrade) a new index whose parts are written from the old file.
      impl_->main.file =
          std::make_unique<H5::H5File>(impl_->main.tmp, H5F_ACC_TRUNC, H5::FileCreatPropList::DEFAULT, EditorAccess());
      WriteNewRoot(*impl_->main.file, impl_->version);
      if (upgrade) {
        H5::H5File old(target, H5F_ACC_RDONLY);
        CopyRootAttributes(old, *impl_->main.file);
      }
      if (impl_->Parts() && !impl_->parts) {
        H5::Group root = impl_->main.file->openGroup("/");
        // An upgraded file keeps its id (validated as a string) if it can name a parts directory.
        if (!IsPartsId(GetAttrString(root, "catalogue_id"))) SetAttr(root, "catalogue_id", RandomId());
        PartsLayout layout = LayoutFor(index);
        layout.SetId(GetAttrString(root, "catalogue_id"));
        impl_->parts = std::make_unique<PartsReader>(path, layout);
        if (!exists) RemoveAbandonedFirstEdits(index);  // what a killed first edit of this name left
        impl_->PreparePartsDir(shown, lock_timeout_s, !exists);
        impl_->RemoveOrphans(*impl_->main.file);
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
  return Guard(impl_->path, [&] { return impl_->Source().Has(name); });
}
std::vector<std::string> CatalogueEditor::Scenes() const {
  return Guard(impl_->path, [&] { return Children(impl_->Source().Scenes()); });
}
SceneRecord CatalogueEditor::LoadScene(const std::string& name, bool with_frames) const {
  return Guard(impl_->path, [&] { return ReadScene(impl_->Source(), name, FramesFor(with_frames)); });
}

void CatalogueEditor::RemoveScene(const std::string& name) {
  Guard(impl_->path, [&] {
    H5::Group scenes = impl_->File().openGroup("/scenes");
    if (HasChild(scenes, name)) scenes.unlink(name);
    const H5::Group root = impl_->File().openGroup("/");
    if (HasChild(root, kSummaryGroup) && HasChild(root.openGroup(kSummaryGroup), name))
      root.openGroup(kSummaryGroup).unlink(name);
    const auto it = impl_->scene_parts.find(name);
    if (it != impl_->scene_parts.end()) {
      it->second.Discard();
      impl_->scene_parts.erase(it);
      impl_->open_parts.remove(name);
    }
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
    H5::Group g;
    if (impl_->Parts()) {
      std::string part;
      impl_->scene_parts.emplace(s.name, impl_->NewPart(s.name, &part));
      impl_->LinkPart(false, s.name, part);
      g = impl_->Use(s.name).openGroup("/");
    } else {
      g = scenes.createGroup(s.name);
    }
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
        impl_->StoreFrame(g, part, key, frame, "scene " + s.name + " " + part);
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
    const auto fresh = impl_->new_frames.find(key);
    if (fresh != impl_->new_frames.end()) {
      if (width) *width = fresh->second.first;
      if (height) *height = fresh->second.second;
      return true;
    }
    H5::Group g = impl_->Parts()
                      ? impl_->parts->Open(impl_->parts->PartOf(impl_->File(), true, key), true, key).openGroup(key)
                      : root.openGroup(kFramesGroup).openGroup(key);
    if (width) *width = static_cast<int>(GetAttrDouble(g, "width"));
    if (height) *height = static_cast<int>(GetAttrDouble(g, "height"));
    return true;
  });
}

bool CatalogueEditor::HasSample(const std::string& scene, const std::string& name) const {
  return Guard(impl_->path, [&] {
    const SceneSource src = impl_->Source();
    if (!src.Has(scene)) return false;
    H5::Group g = src.Scene(scene);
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
    if (!impl_->Source().Has(s.scene)) throw Error("no scene '" + s.scene + "' for sample " + s.name);
    s.frame.Check("sample " + s.Id());
    if (s.image_mask.size() != s.frame.Pixels()) throw Error("sample " + s.Id() + ": image_mask has the wrong size");
    if (s.kind == SampleKind::kView && !(s.overlap >= 0 && s.overlap <= 1))
      throw Error("sample " + s.Id() + ": overlap " + std::to_string(s.overlap) + " is not in [0, 1]");
    {
      const H5::Group current = impl_->Source().Scene(s.scene);
      if (HasChild(current.openGroup("samples"), s.name) && !replace)
        throw Error("sample '" + s.Id() + "' already exists (use --replace to replace it)");
    }
    H5::Group samples = impl_->SceneForWrite(s.scene).openGroup("samples");
    if (HasChild(samples, s.name)) samples.unlink(s.name);
    WriteFrame(samples, s.name, s.frame);
    H5::Group g = samples.openGroup(s.name);
    WriteSampleBody(g, s);
    return 0;
  });
}

bool CatalogueEditor::AddPairSample(const std::string& scene, bool replace) {
  return Guard(impl_->path, [&] {
    if (!impl_->Source().Has(scene)) throw Error("no scene '" + scene + "' for a pair sample");
    {
      const H5::Group current = impl_->Source().Scene(scene);
      if (GetAttrString(current, "b_origin") != "captured")
        throw Error("scene " + scene +
                    ": B was synthesized from A, so it has no pair sample (a pair needs a captured B)");
      if (HasChild(current.openGroup("samples"), kPairSampleName) && !replace) return false;
    }
    H5::Group g = impl_->SceneForWrite(scene);
    H5::Group samples = g.openGroup("samples");
    if (HasChild(samples, kPairSampleName)) samples.unlink(kPairSampleName);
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
    // B's pixels are stored once: the sample's datasets are further (hard) links to them, or, where
    // B is a frame of a frames part (version 3), external links to the same frame.
    ExternalLinkValue b;
    const bool external = ReadExternalLink(g.getId(), "B", &b);
    for (const char* d : {"rgb", "xyz"}) {
      const std::string from = std::string("B/") + d, object = b.object + "/" + d;
      if (external ? H5Lcreate_external(b.file.c_str(), object.c_str(), sg.getId(), d, H5P_DEFAULT, H5P_DEFAULT) < 0
                   : H5Lcreate_hard(g.getId(), from.c_str(), sg.getId(), d, H5P_DEFAULT, H5P_DEFAULT) < 0)
        throw Error("scene " + scene + ": cannot link the pair sample's " + d + " to " + from);
    }
    WriteSampleBody(sg, s);
    return true;
  });
}

void CatalogueEditor::Commit() {
  Impl& m = *impl_;
  try {
    Guard(m.path, [&] {
      {
        H5::Group root = m.File().openGroup("/");
        SetAttr(root, "tool_version", std::string(kVersion));
        SetAttr(root, "modified_utc", NowUtc());
        if (m.Parts()) SetAttrInt(root, "next_part", m.next_generation);
      }
      if (m.Parts()) {
        // The parts first, each closed, read back, fsynced and renamed to its new name (which no
        // index names yet): frames before the scenes that link them. Then the index: its rename is
        // the commit. A kill before it leaves the old index and orphan parts (SCHEMA.md).
        if (m.frames_part) {
          m.frames_part->Close();
          {
            H5::H5File check(m.frames_part->tmp, H5F_ACC_RDONLY);
            ValidateFramesPart(check.getId(), m.frames_part->tmp);
          }
          m.frames_part->Install();
          m.installed.push_back(m.frames_part->target);
        }
        // Each scene's summary in the index, from its new part as read back (SCHEMA.md "Scene
        // summaries"); one too large for the limit is left out (readers then read the part).
        H5::Group root = m.File().openGroup("/");
        H5::Group summaries =
            HasChild(root, kSummaryGroup) ? root.openGroup(kSummaryGroup) : root.createGroup(kSummaryGroup);
        const std::size_t max_summary = CatalogueSchemaTable()["max_json_bytes"].get<std::size_t>();
        for (auto& [name, part] : m.scene_parts) {
          part.Close();
          {
            H5::H5File check(part.tmp, H5F_ACC_RDONLY);
            ValidateScenePart(check.getId(), part.tmp, m.parts->layout,
                              [&](const std::string& p, const std::string& k) { m.parts->Open(p, true, k); });
            const std::string text = SummaryOf(check, name, fs::path(part.target).filename().string());
            if (HasChild(summaries, name)) summaries.unlink(name);
            if (text.size() <= max_summary) WriteText(summaries, name, text);
          }
          part.Install();
          m.installed.push_back(part.target);
        }
        FsyncPath(m.parts->layout.dir);
        // Before the index names them: no generation it names is used again, even once it is removed.
        RaiseHighWater(m.parts->layout.dir, m.next_generation);
        // Test hook (tests/dataset/dataset_writers_test.sh): a writer killed between its parts and
        // its index, exactly.
        const char* kill = std::getenv("MDREG_TEST_KILL_BEFORE_INDEX");
        if (kill && std::string(kill) == "1") std::raise(SIGKILL);
      }
      m.main.Close();
      {
        // Read the copy back before it replaces anything: a truncated file never goes into place.
        H5::H5File check(m.main.tmp, H5F_ACC_RDONLY);
        CheckSchema(check, m.main.tmp, fs::absolute(m.target).string());
      }
      m.main.Install();
      m.committed = true;
      const fs::path target(m.target);
      FsyncPath(target.has_parent_path() ? target.parent_path().string() : std::string("."));
      if (m.first_edit) {  // committed: an index names the id now
        std::error_code ec;
        fs::remove(m.parts->layout.dir + "/" + kFirstEditMarker, ec);
      }
      return 0;
    });
  } catch (...) {
    if (!m.committed) m.Discard();
    throw;
  }
}

std::size_t CatalogueEditor::SummarizeMissing(std::size_t* removed) {
  if (removed) *removed = 0;
  return Guard(impl_->path, [&] {
    Impl& m = *impl_;
    if (!m.Parts()) return std::size_t{0};
    H5::Group root = m.File().openGroup("/");
    H5::Group summaries =
        HasChild(root, kSummaryGroup) ? root.openGroup(kSummaryGroup) : root.createGroup(kSummaryGroup);
    const std::size_t max_summary = CatalogueSchemaTable()["max_json_bytes"].get<std::size_t>();
    std::size_t added = 0;
    for (const std::string& name : Children(root.openGroup("scenes"))) {
      if (m.scene_parts.count(name)) continue;  // summarized at Commit
      const std::string part = m.parts->PartOf(m.File(), false, name);
      const std::string text = SummaryOf(m.parts->Open(part, false), name, part);
      if (HasChild(summaries, name)) {
        const std::string where = "/" + std::string(kSummaryGroup) + "/" + Printable(name);
        // One that cannot be read or parsed (which info refuses), or that disagrees with its part
        // (changed by other means: verify names it), is written again from its part.
        try {
          const std::string stored = ReadTextDataset(summaries, name);
          if (ParseSummary(stored, where, name).part == part) {
            const std::string fields = SummaryDifference(Json::parse(stored), Json::parse(text));
            if (fields.empty()) continue;
            std::cerr << "replacing " << SummaryDisagrees(where, m.parts->layout.PathOf(part), fields) << "\n";
          }
        } catch (const Error& e) {
          std::cerr << "replacing a summary that cannot be used: " << e.what() << "\n";
        }
        summaries.unlink(name);
        if (text.size() > max_summary && removed) ++*removed;  // none in its place: info reads the part
      }
      if (text.size() > max_summary) continue;
      WriteText(summaries, name, text);
      ++added;
    }
    return added;
  });
}

int UpgradeCatalogue(const std::string& path, double lock_timeout_s, std::string* report) {
  const std::string target = ResolveLinks(path);
  {
    if (!fs::exists(target)) throw Error(path + ": no such catalogue file");
    const int version = Catalogue::Open(path).attributes()["schema_version"].get<int>();
    if (version >= kPartsVersion) {
      // A version-3 index written before scene summaries gets them (the index alone is rewritten).
      CatalogueEditor editor(path, lock_timeout_s);
      std::size_t removed = 0;
      const std::size_t added = editor.SummarizeMissing(&removed);
      if (added || removed) editor.Commit();
      *report = path + ": already schema version " + std::to_string(version) +
                (added ? "; wrote the summaries of " + std::to_string(added) + " scene(s)" : "") +
                (removed ? "; removed " + std::to_string(removed) +
                               " summary(ies) now over max_json_bytes (info reads those scenes' parts)"
                         : "") +
                (added || removed ? "" : "; nothing to do");
      return version;
    }
  }
  CatalogueEditor editor(path, lock_timeout_s, /*upgrade=*/true);  // takes the lock, then re-reads
  const Catalogue old = Catalogue::Open(path);
  const int version = old.attributes()["schema_version"].get<int>();
  if (version >= kPartsVersion) {
    *report = path + ": already schema version " + std::to_string(version) + "; nothing to do";
    return version;
  }
  // Which scenes' A and B are stored frames (hard links to /frames/<key>): by object address.
  std::map<haddr_t, std::string> frame_of;
  std::size_t samples = 0;
  Guard(path, [&] {
    H5::H5File f(target, H5F_ACC_RDONLY);
    const H5::Group root = f.openGroup("/");
    if (!HasChild(root, kFramesGroup)) return 0;
    for (const std::string& key : Children(root.openGroup(kFramesGroup))) {
      H5O_info_t info;
      const std::string rgb = std::string("/") + kFramesGroup + "/" + key + "/rgb";
      if (H5Oget_info_by_name(f.getId(), rgb.c_str(), &info, H5P_DEFAULT) < 0) throw Error("cannot read " + rgb);
      frame_of[info.addr] = key;
    }
    return 0;
  });
  auto key_of = [&](const std::string& scene, const char* part) {
    H5::H5File f(target, H5F_ACC_RDONLY);
    H5O_info_t info;
    const std::string rgb = "/scenes/" + scene + "/" + part + "/rgb";
    if (H5Oget_info_by_name(f.getId(), rgb.c_str(), &info, H5P_DEFAULT) < 0) throw Error(path + ": cannot read " + rgb);
    const auto it = frame_of.find(info.addr);
    return it == frame_of.end() ? std::string() : it->second;
  };
  for (const std::string& name : old.Scenes()) {
    SceneRecord scene = old.LoadScene(name, SceneFrames::kBoth);
    scene.a_frame_key = key_of(name, "A");
    scene.b_frame_key = key_of(name, "B");
    editor.AddScene(scene);
    for (const SampleInfo& info : old.Samples(name)) {
      ++samples;
      if (info.kind == SampleKind::kPair)
        editor.AddPairSample(name);
      else
        editor.AddSample(old.LoadSample(name, info.name));
    }
  }
  editor.Commit();
  *report = path + ": schema version " + std::to_string(version) + " -> " + std::to_string(kCatalogueVersion) + ", " +
            std::to_string(old.Scenes().size()) + " scene(s), " + std::to_string(samples) + " sample(s), " +
            std::to_string(frame_of.size()) + " stored frame(s); parts in " + Catalogue::Open(path).PartsDirectory();
  return kCatalogueVersion;
}

void RemoveCatalogue(const std::string& path, double lock_timeout_s, std::string* report) {
  std::error_code ec;
  if (fs::is_symlink(fs::symlink_status(path, ec)))
    throw Error(path + ": is a symbolic link; expected the catalogue file itself (remove the file it names)");
  if (!fs::exists(path)) {
    // A first edit of it killed before its commit leaves a parts directory no index names, and
    // its copy of the index.
    std::size_t removed = 0, temps = 0;
    const fs::path p(path);
    if (fs::is_directory(p.has_parent_path() ? p.parent_path() : fs::path("."))) {
      const FileLock lock(LockPathFor(path), lock_timeout_s, "catalogue " + path);
      removed = RemoveAbandonedFirstEdits(fs::absolute(path).string());
      temps = RemoveStaleTemps(path);
    }
    if (!removed && !temps) throw Error(path + ": no such catalogue file");
    *report = path + ": no such catalogue file; removed what first edits of it killed before they committed left: " +
              std::to_string(removed) + " parts directory(ies), " + std::to_string(temps) +
              " temporary index copy(ies)";
    return;
  }
  const FileLock lock(LockPathFor(path), lock_timeout_s, "catalogue " + path);
  std::string parts_dir, id;
  {
    const Catalogue cat = Catalogue::Open(path);  // validated: only a catalogue is removed
    parts_dir = cat.PartsDirectory();
    id = cat.attributes().value("catalogue_id", "");
  }
  RemoveStaleTemps(path);
  if (parts_dir.empty()) {
    fs::remove(path, ec);
    if (ec) throw Error(path + ": cannot remove the catalogue: " + ec.message());
    *report = path + ": removed";
    return;
  }
  PartsLayout layout = LayoutFor(fs::absolute(path).string());
  layout.SetId(id);
  const FileLock parts_lock(PartsLockPath(layout.base, id), lock_timeout_s, "catalogue " + path + " (parts)");
  const bool have_dir = fs::is_directory(fs::symlink_status(layout.dir, ec));
  if (have_dir) {
    // The generations this index named stay used (an index written before the high-water mark
    // may be past it): a saved copy of it put back never reads another edit's part.
    const long long next = Guard(path, [&] {
      const H5::H5File f(path, H5F_ACC_RDONLY);
      const H5::Group r = f.openGroup("/");
      return HasAttr(r, "next_part") ? static_cast<long long>(GetAttrDouble(r, "next_part")) : 1LL;
    });
    RaiseHighWater(layout.dir, std::max(next, RemoveUnnamedParts(layout.dir, {}, path, false) + 1));
  }
  fs::remove(path, ec);
  if (ec) throw Error(path + ": cannot remove the catalogue: " + ec.message());
  FsyncPath(layout.base);
  // What the copies left in the directory name stays; the rest goes.
  const NamedParts others = PartsNamedInDirectory(layout);
  const std::set<std::string>& named = others.parts;
  if (!others.unknown.empty()) {
    WarnUnknownIndices(path, layout.dir, others.unknown);
    *report = path + ": removed; its parts in " + layout.dir +
              " were kept: files beside it that may be indices of the same catalogue_id could not be read (the "
              "next writer of a copy removes the parts no index names)";
    return;
  }
  if (have_dir) RemoveUnnamedParts(layout.dir, named, path);
  std::size_t left = 0;
  for (auto it = fs::directory_iterator(layout.dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec))
    if (it->path().filename() != kHighWater) ++left;
  bool dir_gone = !have_dir;
  if (left == 0 && have_dir && others.indices == 0) {
    fs::remove(layout.dir + "/" + kHighWater, ec);  // no index of the id is left to use a generation
    dir_gone = fs::remove(layout.dir, ec) && !ec;
  }
  if (!named.empty())
    *report = path + ": removed, and the parts in " + layout.dir + " that no other index names (" +
              std::to_string(named.size()) + " part(s) kept for the copies beside it)";
  else if (dir_gone)
    *report = path + ": removed, and its parts directory " + layout.dir;
  else if (others.indices > 0)
    *report = path + ": removed, and its parts in " + layout.dir + "; the directory stays for the " +
              std::to_string(others.indices) + " other index(es) of catalogue_id " + id + " beside it";
  else
    *report = path + ": removed, and its parts directory " + layout.dir + " emptied of parts (" + std::to_string(left) +
              " other file(s) left)";
}

}  // namespace mdreg
