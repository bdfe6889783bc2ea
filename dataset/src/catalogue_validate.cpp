// The catalogue's structure checked against the schema table before anything is read. HDF5's C
// API is used for the checks: they look only at links, types, dataspaces and storage layouts, and
// measure strings before reading them; no pixel is read.
#include "catalogue_validate.hpp"

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <cstring>
#include <mutex>
#include <optional>
#include <sstream>
#include <string_view>
#include <vector>

#include "mdreg/catalogue_schema_json.hpp"  // generated from dataset/schema/catalogue.json
#include "mdreg/error.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/files.hpp"

namespace fs = std::filesystem;

namespace mdreg {

const Json& CatalogueSchemaTable() {
  static const Json table = Json::parse(kCatalogueSchemaJson);
  return table;
}

void DisableHdf5Plugins() {
  // Process-wide: a catalogue names a filter by number, and HDF5 would otherwise search
  // HDF5_PLUGIN_PATH for a library providing it and run that library's code.
  H5PLset_loading_state(0);
}

namespace {

// The byte length of a variable-length string, measured without reading it. Such a string is
// stored as its length (4 bytes, little endian) and the address of its bytes in the file's global
// heap; reading it loads it whole (a 200 MB attribute cost 1.6 GB), and HDF5 has no call for the
// length alone. A conversion registered for a private opaque type is handed the stored form and
// copies the length out. HDF5 1.10 (Debian 12) converts from the stored form; a library that
// hands over anything else (another size) gets -1 back, and the caller measures by reading.
constexpr char kLengthTag[] = "mdreg.vlen_string_length";
thread_local std::size_t t_stored_vlen_size = 0;  // 4 + sizeof(address) + 4 in the file being read

herr_t CopyStoredLength(hid_t src, hid_t dst, H5T_cdata_t* cdata, size_t n, size_t buf_stride, size_t, void* buf, void*,
                        hid_t) {
  if (cdata->command == H5T_CONV_INIT) {
    if (H5Tis_variable_str(src) <= 0 || H5Tget_class(dst) != H5T_OPAQUE) return -1;
    char* tag = H5Tget_tag(dst);
    const bool ours = tag && std::strcmp(tag, kLengthTag) == 0;
    if (tag) H5free_memory(tag);
    if (!ours) return -1;
    cdata->need_bkg = H5T_BKG_NO;
    return 0;
  }
  if (cdata->command != H5T_CONV_CONV) return 0;
  const std::size_t src_size = H5Tget_size(src);
  if (t_stored_vlen_size == 0 || src_size != t_stored_vlen_size) return -1;
  auto* bytes = static_cast<unsigned char*>(buf);
  for (size_t i = 0; i < n; ++i) {  // in place, front to back: element i is written below where i+1 is read
    const unsigned char* p = bytes + i * (buf_stride ? buf_stride : src_size);
    const std::uint64_t length = p[0] | p[1] << 8 | p[2] << 16 | static_cast<std::uint64_t>(p[3]) << 24;
    std::memcpy(bytes + i * (buf_stride ? buf_stride : sizeof length), &length, sizeof length);
  }
  return 0;
}

hid_t StoredLengthType() {
  static hid_t type = H5I_INVALID_HID;
  static std::once_flag once;
  std::call_once(once, [] {
    type = H5Tcreate(H5T_OPAQUE, sizeof(std::uint64_t));
    H5Tset_tag(type, kLengthTag);
    const hid_t vstr = H5Tcopy(H5T_C_S1);
    H5Tset_size(vstr, H5T_VARIABLE);
    H5Tregister(H5T_PERS_SOFT, "mdreg_vlen_string_length", vstr, type, CopyStoredLength);
    H5Tclose(vstr);
  });
  return type;
}

// Closes an HDF5 id of any kind when it goes out of scope.
struct Id {
  hid_t id = H5I_INVALID_HID;
  explicit Id(hid_t i) : id(i) {}
  ~Id() {
    if (id >= 0) H5Idec_ref(id);
  }
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  bool ok() const { return id >= 0; }
};

// One link of the file, as H5Lvisit reports it.
struct LinkEntry {
  std::string name;  // relative to the root group
  H5L_type_t type;
  std::size_t value_size;  // soft and external links: the size of the link's value
};

herr_t CollectLink(hid_t, const char* name, const H5L_info_t* info, void* data) {
  try {
    static_cast<std::vector<LinkEntry>*>(data)->push_back(
        {name, info->type, info->type == H5L_TYPE_HARD ? 0 : info->u.val_size});
    return 0;
  } catch (...) {
    return -1;  // nothing may unwind through HDF5's C frames
  }
}

// Well-formed UTF-8 (Unicode 15, table 3-7: no overlong forms, no surrogates, at most U+10FFFF), as
// Python's strict decoder takes it: names are text, and h5py hands other names out as bytes.
bool IsUtf8(const std::string& text) {
  const auto* s = reinterpret_cast<const unsigned char*>(text.data());
  const std::size_t n = text.size();
  for (std::size_t i = 0; i < n;) {
    const unsigned char c = s[i];
    std::size_t len = 0;
    unsigned char lo = 0x80, hi = 0xbf;  // the range of the second byte
    if (c < 0x80) {
      ++i;
      continue;
    } else if (c >= 0xc2 && c <= 0xdf) {
      len = 2;
    } else if (c >= 0xe0 && c <= 0xef) {
      len = 3;
      if (c == 0xe0) lo = 0xa0;
      if (c == 0xed) hi = 0x9f;
    } else if (c >= 0xf0 && c <= 0xf4) {
      len = 4;
      if (c == 0xf0) lo = 0x90;
      if (c == 0xf4) hi = 0x8f;
    } else {
      return false;
    }
    if (i + len > n || s[i + 1] < lo || s[i + 1] > hi) return false;
    for (std::size_t k = 2; k < len; ++k)
      if (s[i + k] < 0x80 || s[i + k] > 0xbf) return false;
    i += len;
  }
  return true;
}

[[noreturn]] void FailAt(const std::string& path, const std::string& object, const std::string& problem,
                         const std::string& expected) {
  throw Error(path + ": " + Printable(object) + ": " + problem + "; expected " + expected);
}

const char kUtf8Names[] = "names of UTF-8 text (dataset/SCHEMA.md)";

const char kOwnObjects[] = "only groups and datasets of the catalogue file itself (hard links, dataset/SCHEMA.md)";
const char kOwnData[] = "data stored in the catalogue file itself (dataset/SCHEMA.md)";

// What a file is: a whole catalogue (versions 1 and 2), a version-3 index, or one of its parts.
enum class FileRole { kWhole, kIndex, kScenePart, kFramesPart };

struct Checker {
  std::string path;
  const Json& table = CatalogueSchemaTable();
  FileRole role = FileRole::kWhole;
  const PartsLayout* layout = nullptr;                                            // kIndex, kScenePart
  std::function<void(const std::string&, const std::string&)> check_frames_part;  // kScenePart: part, key
  std::string only_key;                                                           // kFramesPart: one frame
  PartsLayout* index_layout = nullptr;  // a version-3 index: gets its catalogue_id, then is `layout`
  bool index_only = false;              // a file of an earlier version is not checked further
  mutable IndexLinks index_links;       // kIndex: what PartLink read, so that no link is read twice

  [[noreturn]] void Fail(const std::string& object, const std::string& problem, const std::string& expected) const {
    throw Error(path + ": " + Printable(object) + ": " + problem + "; expected " + expected);
  }

  // Type names as the Python reader prints them.
  static std::string TypeName(hid_t type) {
    const H5T_class_t c = H5Tget_class(type);
    const std::size_t size = H5Tget_size(type);
    switch (c) {
      case H5T_INTEGER:
        return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + std::to_string(8 * size);
      case H5T_FLOAT:
        return "float" + std::to_string(8 * size);
      case H5T_STRING:
        return "string";
      case H5T_ENUM:
        return "enum";
      case H5T_BITFIELD:
        return "bitfield";
      case H5T_OPAQUE:
        return "opaque";
      case H5T_COMPOUND:
        return "compound";
      case H5T_REFERENCE:
        return "reference";
      case H5T_ARRAY:
        return "array";
      case H5T_VLEN:
        return "vlen";
      case H5T_TIME:
        return "time";
      default:
        return "HDF5 type class " + std::to_string(static_cast<int>(c));
    }
  }
  static bool TypeMatches(hid_t type, const std::string& want) {
    const H5T_class_t c = H5Tget_class(type);
    const std::size_t size = H5Tget_size(type);
    if (want == "float64") return c == H5T_FLOAT && size == 8;
    if (want == "float32") return c == H5T_FLOAT && size == 4;
    if (want == "uint8") return c == H5T_INTEGER && size == 1 && H5Tget_sign(type) == H5T_SGN_NONE;
    if (want == "int") return c == H5T_INTEGER;
    if (want == "float") return c == H5T_FLOAT;
    if (want == "string") return c == H5T_STRING;
    return false;
  }
  static std::vector<hsize_t> Dims(hid_t space) {
    const int rank = H5Sget_simple_extent_ndims(space);
    std::vector<hsize_t> dims(rank > 0 ? rank : 0);
    if (rank > 0) H5Sget_simple_extent_dims(space, dims.data(), nullptr);
    return dims;
  }
  // Shapes as Python (and the Python reader) print them: (), (4,), (48, 64).
  template <class T>
  static std::string Shape(const std::vector<T>& dims) {
    std::ostringstream s;
    s << "(";
    for (std::size_t i = 0; i < dims.size(); ++i) s << (i ? ", " : "") << dims[i];
    return s.str() + (dims.size() == 1 ? ",)" : ")");
  }

  // Whether `name` (possibly "A/rgb") exists below loc, each step checked.
  static bool Exists(hid_t loc, const std::string& name) {
    std::size_t from = 0;
    while (true) {
      const std::size_t slash = name.find('/', from);
      const std::string prefix = name.substr(0, slash);
      if (H5Lexists(loc, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
      if (slash == std::string::npos) return H5Oexists_by_name(loc, name.c_str(), H5P_DEFAULT) > 0;
      from = slash + 1;
    }
  }
  static H5O_type_t ObjType(hid_t loc, const std::string& name) {
    H5O_info_t info;
    // The basic fields only: all of them (H5Oget_info_by_name) also count the header's attributes
    // and messages, which 9000 links of a 3000-scene index made a tenth of opening it.
    if (H5Oget_info_by_name2(loc, name.c_str(), &info, H5O_INFO_BASIC, H5P_DEFAULT) < 0) return H5O_TYPE_UNKNOWN;
    return info.type;
  }

  void Group(hid_t loc, const std::string& where, const std::string& name) const {
    if (!Exists(loc, name)) Fail(where + "/" + name, "missing", "a group");
    if (ObjType(loc, name) != H5O_TYPE_GROUP) Fail(where + "/" + name, "is not a group", "a group");
  }

  // -- strings: measured before they are read ------------------------------------------------
  std::uint64_t LimitFor(const std::string& name) const {
    for (const auto& j : table["json_strings"])
      if (j == name) return table["max_json_bytes"].get<std::uint64_t>();
    return table["max_string_bytes"].get<std::uint64_t>();
  }

  // The bytes of every element of a string attribute (is_attr) or dataset, before reading it:
  // fixed-length strings by their declared size, variable-length ones by their stored lengths.
  std::uint64_t StringBytes(hid_t obj, hid_t type, hid_t space, bool is_attr, const std::string& object) const {
    const hssize_t count = H5Sget_simple_extent_npoints(space);
    const std::size_t n = count > 0 ? static_cast<std::size_t>(count) : 0;
    if (H5Tis_variable_str(type) <= 0) return static_cast<std::uint64_t>(n) * H5Tget_size(type);
    if (n == 0) return 0;
    std::vector<std::uint64_t> lengths(n, 0);
    const hid_t probe = StoredLengthType();
    // A conversion buffer of the lengths' own size: HDF5 callocs its default 1 MiB for each
    // converting read (3000 scene summaries measured at an index's open).
    Id xfer(is_attr ? H5I_INVALID_HID : H5Pcreate(H5P_DATASET_XFER));
    if (!is_attr && (!xfer.ok() || H5Pset_buffer(xfer.id, std::max<std::size_t>(n, 1) * 64, nullptr, nullptr) < 0))
      Fail(object, "cannot be measured", "a string");
    if ((is_attr ? H5Aread(obj, probe, lengths.data())
                 : H5Dread(obj, probe, H5S_ALL, H5S_ALL, xfer.id, lengths.data())) >= 0) {
      std::uint64_t sum = 0;
      for (std::uint64_t l : lengths) sum += l;
      return sum;
    }
    // This HDF5 does not hand over the stored form: measure by reading.
    Id mem(H5Tcopy(H5T_C_S1));
    H5Tset_size(mem.id, H5T_VARIABLE);
    std::vector<char*> texts(n, nullptr);
    if ((is_attr ? H5Aread(obj, mem.id, texts.data())
                 : H5Dread(obj, mem.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, texts.data())) < 0)
      Fail(object, "cannot be read", "a string");
    std::uint64_t sum = 0;
    for (char* t : texts) {
      if (t) sum += std::strlen(t);
      H5free_memory(t);
    }
    return sum;
  }

  // Refuses a string longer than `limit` bytes (measured before it is read) and a fixed-length
  // one with bytes after a NUL ("exact\0junk": C reads "exact", Python the whole).
  void CheckString(hid_t obj, bool is_attr, const std::string& object, std::uint64_t limit) const {
    Id type(is_attr ? H5Aget_type(obj) : H5Dget_type(obj));
    Id space(is_attr ? H5Aget_space(obj) : H5Dget_space(obj));
    if (!type.ok() || !space.ok()) Fail(object, "cannot be opened", "a string");
    if (H5Tget_class(type.id) != H5T_STRING) return;
    const std::uint64_t bytes = StringBytes(obj, type.id, space.id, is_attr, object);
    if (bytes > limit)
      Fail(object, "is a string of " + std::to_string(bytes) + " bytes",
           "at most " + std::to_string(limit) + " bytes (dataset/SCHEMA.md)");
    if (H5Tis_variable_str(type.id) > 0 || bytes == 0) return;
    std::vector<char> buf(bytes);
    if ((is_attr ? H5Aread(obj, type.id, buf.data())
                 : H5Dread(obj, type.id, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data())) < 0)
      Fail(object, "cannot be read", "a string");
    const std::size_t size = H5Tget_size(type.id);
    for (std::size_t at = 0; at < buf.size(); at += size) {
      const char* s = buf.data() + at;
      const char* nul = static_cast<const char*>(std::memchr(s, 0, size));
      if (nul && std::any_of(nul, s + size, [](char c) { return c != 0; }))
        Fail(object, "holds a NUL byte inside the string", "a string without NUL bytes (dataset/SCHEMA.md)");
    }
  }

  std::string ReadString(hid_t attr, hid_t type, const std::string& object) const {
    CheckString(attr, true, object, table["max_string_bytes"].get<std::uint64_t>());
    if (H5Tis_variable_str(type) > 0) {
      Id mem(H5Tcopy(H5T_C_S1));
      H5Tset_size(mem.id, H5T_VARIABLE);
      H5Tset_cset(mem.id, H5Tget_cset(type));
      char* text = nullptr;
      if (H5Aread(attr, mem.id, &text) < 0 || !text) Fail(object, "cannot be read", "a string");
      std::string out(text);
      H5free_memory(text);
      return out;
    }
    const std::size_t size = H5Tget_size(type);
    std::vector<char> buf(size + 1, 0);
    Id mem(H5Tcopy(type));
    if (H5Aread(attr, mem.id, buf.data()) < 0) Fail(object, "cannot be read", "a string");
    return std::string(buf.data());
  }

  // Every element of a string attribute already measured by CheckString.
  std::vector<std::string> ReadStrings(hid_t attr, hid_t type) const {
    Id space(H5Aget_space(attr));
    const hssize_t count = H5Sget_simple_extent_npoints(space.id);
    const std::size_t n = count > 0 ? static_cast<std::size_t>(count) : 0;
    std::vector<std::string> out;
    if (n == 0) return out;
    if (H5Tis_variable_str(type) > 0) {
      Id mem(H5Tcopy(H5T_C_S1));
      H5Tset_size(mem.id, H5T_VARIABLE);
      std::vector<char*> texts(n, nullptr);
      if (H5Aread(attr, mem.id, texts.data()) < 0) return out;
      for (char* t : texts) {
        out.emplace_back(t ? t : "");
        H5free_memory(t);
      }
      return out;
    }
    const std::size_t size = H5Tget_size(type);
    std::vector<char> buf(n * size);
    if (H5Aread(attr, type, buf.data()) < 0) return out;
    for (std::size_t i = 0; i < n; ++i) out.emplace_back(buf.data() + i * size, strnlen(buf.data() + i * size, size));
    return out;
  }

  // Checks every attribute of `spec` on loc; returns the integer values of the int attributes.
  Json Attrs(hid_t loc, const std::string& where, const Json& spec) const {
    Json values = Json::object();
    if (!spec.contains("attrs")) return values;
    for (const auto& [name, want] : spec["attrs"].items()) {
      const std::string object = where + " attribute '" + name + "'";
      if (H5Aexists(loc, name.c_str()) <= 0)
        Fail(where, "has no attribute " + name, "a scalar " + want.get<std::string>());
      Id attr(H5Aopen(loc, name.c_str(), H5P_DEFAULT));
      Id type(H5Aget_type(attr.id));
      Id space(H5Aget_space(attr.id));
      if (!attr.ok() || !type.ok() || !space.ok())
        Fail(object, "cannot be opened", "a scalar " + want.get<std::string>());
      if (!TypeMatches(type.id, want.get<std::string>())) {
        std::string value;
        const H5T_class_t c = H5Tget_class(type.id);
        double v = 0;
        if ((c == H5T_INTEGER || c == H5T_FLOAT) && H5Sget_simple_extent_type(space.id) == H5S_SCALAR &&
            H5Aread(attr.id, H5T_NATIVE_DOUBLE, &v) >= 0) {
          std::ostringstream shown;
          shown << " (" << v << ")";
          value = shown.str();
        }
        Fail(object, "has type " + TypeName(type.id) + value, "a scalar " + want.get<std::string>());
      }
      if (H5Sget_simple_extent_type(space.id) != H5S_SCALAR)
        Fail(object, "has shape " + Shape(Dims(space.id)), "a scalar " + want.get<std::string>());
      if (want == "string") CheckString(attr.id, true, object, LimitFor(name));
      if (want == "int") {
        long long v = 0;
        if (H5Aread(attr.id, H5T_NATIVE_LLONG, &v) < 0) Fail(object, "cannot be read", "an integer");
        values[name] = v;
      } else if (want == "string" && spec.contains("choices") && spec["choices"].contains(name)) {
        const std::string v = ReadString(attr.id, type.id, object);
        bool found = false;
        std::string list;
        for (const auto& c : spec["choices"][name]) {
          found = found || c == v;
          list += (list.empty() ? "" : " | ") + c.get<std::string>();
        }
        if (!found) Fail(object, "is '" + Printable(v) + "'", list);
      }
    }
    return values;
  }

  // Every attribute of the root group (the readers return them all): a number, or a string within
  // the string limit; nothing that points into the heap or elsewhere.
  void RootAttributes(hid_t root) const {
    H5O_info_t info;
    if (H5Oget_info(root, &info) < 0) Fail("/", "cannot be read", "an HDF5 root group");
    const std::uint64_t limit = table["max_string_bytes"].get<std::uint64_t>();
    for (hsize_t i = 0; i < info.num_attrs; ++i) {
      Id attr(H5Aopen_by_idx(root, ".", H5_INDEX_NAME, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT));
      if (!attr.ok()) Fail("/", "has an attribute that cannot be opened", "readable attributes");
      const ssize_t n = H5Aget_name(attr.id, 0, nullptr);
      std::string name(n > 0 ? static_cast<std::size_t>(n) : 0, '\0');
      if (n > 0) H5Aget_name(attr.id, name.size() + 1, name.data());
      const std::string object = "/ attribute '" + name + "'";
      if (!IsUtf8(name)) Fail(object, "has a name that is not UTF-8", kUtf8Names);
      Id type(H5Aget_type(attr.id));
      const H5T_class_t c = H5Tget_class(type.id);
      if (c == H5T_STRING) {
        CheckString(attr.id, true, object, limit);
        for (const std::string& text : ReadStrings(attr.id, type.id))
          if (!IsUtf8(text)) Fail(object, "is not UTF-8 text", "UTF-8 text (dataset/SCHEMA.md)");
        continue;
      }
      if (c != H5T_INTEGER && c != H5T_FLOAT && c != H5T_ENUM)
        Fail(object, "has type " + TypeName(type.id), "a number or a string (dataset/SCHEMA.md)");
      const hsize_t bytes = H5Aget_storage_size(attr.id);
      if (bytes > limit)
        Fail(object, "holds " + std::to_string(bytes) + " bytes",
             "at most " + std::to_string(limit) + " bytes (dataset/SCHEMA.md)");
    }
  }

  // -- a catalogue names only itself ---------------------------------------------------------
  // The value of a soft or external link, for the message (never followed).
  static std::string LinkTarget(hid_t root, const LinkEntry& link) {
    if (link.value_size == 0 || link.value_size > 65536) return "?";
    std::vector<char> buf(link.value_size + 1, 0);
    if (H5Lget_val(root, link.name.c_str(), buf.data(), link.value_size, H5P_DEFAULT) < 0) return "?";
    std::string shown;
    if (link.type == H5L_TYPE_EXTERNAL) {
      unsigned flags = 0;
      const char* file = nullptr;
      const char* object = nullptr;
      if (H5Lunpack_elink_val(buf.data(), link.value_size, &flags, &file, &object) < 0 || !file || !object) return "?";
      shown = std::string(file) + ":" + object;
    } else {
      shown = buf.data();
    }
    return shown.size() > 256 ? shown.substr(0, 256) + "..." : shown;
  }

  // A dataset's storage: in this file (no virtual or external storage), only the built-in filters
  // of the table (no plugin is ever looked for), and chunks no smaller than the table's minimum
  // (a million 4-byte chunks took 12 s and 3.6 GB to read).
  void Storage(hid_t root, const std::string& name, const std::string& object) const {
    Id d(H5Dopen2(root, name.c_str(), H5P_DEFAULT));
    Storage(d.id, object);
  }
  // `d` an open dataset (or an invalid id: it could not be opened).
  void Storage(hid_t d, const std::string& object) const {
    Id dcpl(d >= 0 ? H5Dget_create_plist(d) : H5I_INVALID_HID);
    Id type(d >= 0 ? H5Dget_type(d) : H5I_INVALID_HID);
    Id space(d >= 0 ? H5Dget_space(d) : H5I_INVALID_HID);
    if (d < 0 || !dcpl.ok() || !type.ok() || !space.ok()) Fail(object, "cannot be opened", "a dataset");
    const H5D_layout_t layout = H5Pget_layout(dcpl.id);
    if (layout == H5D_VIRTUAL) Fail(object, "is a virtual dataset (its data is read from other files)", kOwnData);
    if (H5Pget_external_count(dcpl.id) > 0) {
      char file[257] = {0};
      off_t offset = 0;
      hsize_t size = 0;
      H5Pget_external(dcpl.id, 0, sizeof file - 1, file, &offset, &size);
      Fail(object, "stores its data in the external file '" + Printable(file) + "'", kOwnData);
    }
    std::string allowed;
    for (const auto& [id, filter] : table["filters"].items())
      allowed += (allowed.empty() ? "" : ", ") + filter.get<std::string>() + " (" + id + ")";
    const int filters = H5Pget_nfilters(dcpl.id);
    for (int i = 0; i < filters; ++i) {
      unsigned flags = 0, config = 0;
      std::size_t values = 0;
      char filter_name[65] = {0};
      const H5Z_filter_t id = H5Pget_filter2(dcpl.id, static_cast<unsigned>(i), &flags, &values, nullptr,
                                             sizeof filter_name - 1, filter_name, &config);
      if (id < 0 || !table["filters"].contains(std::to_string(id)))
        Fail(object, "uses HDF5 filter " + std::to_string(id) + " ('" + Printable(filter_name) + "')",
             "only the built-in filters " + allowed + " (dataset/SCHEMA.md)");
    }
    if (layout != H5D_CHUNKED) return;
    hsize_t chunk[H5S_MAX_RANK];
    const int rank = H5Pget_chunk(dcpl.id, H5S_MAX_RANK, chunk);
    const double element = static_cast<double>(H5Tget_size(type.id));
    double chunk_bytes = element;
    for (int i = 0; i < rank; ++i) chunk_bytes *= static_cast<double>(chunk[i]);
    const double data_bytes =
        element * static_cast<double>(std::max<hssize_t>(H5Sget_simple_extent_npoints(space.id), 0));
    const double min_bytes = table["min_chunk_bytes"].get<double>();
    if (chunk_bytes < std::min(min_bytes, data_bytes)) {
      std::ostringstream problem;
      problem << "is stored in chunks of " << chunk_bytes << " bytes "
              << Shape(std::vector<hsize_t>(chunk, chunk + std::max(rank, 0)));
      Fail(object, problem.str(),
           "chunks of at least " + std::to_string(static_cast<long long>(min_bytes)) +
               " bytes, or one chunk for the whole dataset (dataset/SCHEMA.md)");
    }
  }

  // Whether `link` (an external link) is one the file's role allows, by the layout's naming rule
  // (SCHEMA.md "What readers check"); throws when it has the place of one but not its form. A
  // scene part's link is followed only after its frames part was checked (check_frames_part).
  bool PartLink(hid_t root, const LinkEntry& link) const {
    const std::string& n = link.name;
    const std::size_t slash = n.find('/');
    ExternalLinkValue value;
    if (!ReadExternalLink(root, n, &value)) Fail("/" + n, "cannot be read", "an external link");
    if (role == FileRole::kIndex) {
      const std::string group = n.substr(0, slash);
      if (slash == std::string::npos || n.find('/', slash + 1) != std::string::npos ||
          (group != "scenes" && group != "frames"))
        return false;
      const std::string part = CheckIndexLink(path, *layout, group == "frames", n.substr(slash + 1), value);
      (group == "frames" ? index_links.frames : index_links.scenes)[n.substr(slash + 1)] = part;
      return true;
    }
    if (role != FileRole::kScenePart) return false;
    // A, B: /<key>; samples/<sample>/rgb and xyz: /<key>/rgb, /<key>/xyz.
    std::string dataset;
    if (n == "A" || n == "B") {
    } else if (n.rfind("samples/", 0) == 0 && std::count(n.begin(), n.end(), '/') == 2 &&
               (n.substr(n.size() - 4) == "/rgb" || n.substr(n.size() - 4) == "/xyz")) {
      dataset = n.substr(n.size() - 3);
    } else {
      return false;
    }
    const std::string form = std::string("an external link to frames.<generation>.h5 : /<key>") +
                             (dataset.empty() ? "" : "/" + dataset) + ", a frames part in " + layout->DirName() +
                             " (dataset/SCHEMA.md)";
    std::string stem, key = value.object;
    long long generation = 0;
    if (!ParsePartName(value.file, &stem, &generation) || stem != "frames")
      Fail("/" + n, "is an external link to the file '" + Printable(value.file) + "'", form);
    if (!dataset.empty()) {
      const std::string tail = "/" + dataset;
      if (key.size() <= tail.size() || key.compare(key.size() - tail.size(), tail.size(), tail) != 0)
        Fail("/" + n, "is an external link to the object '" + Printable(value.object) + "'", form);
      key = key.substr(0, key.size() - tail.size());
    }
    bool plain = key.size() > 1 && key[0] == '/';
    try {
      if (plain) CheckPlainName(key.substr(1), "frame key");
    } catch (const Error&) {
      plain = false;
    }
    if (!plain) Fail("/" + n, "is an external link to the object '" + Printable(value.object) + "'", form);
    CheckPartFile(path, "/" + n, *layout, value.file);
    check_frames_part(value.file, key.substr(1));
    return true;
  }

  // Every link in the file is a hard link, and every dataset keeps its data in this file: checked
  // before any group or dataset is opened by name, so nothing outside the file is ever read,
  // written through or loaded. An index's summaries/<scene> datasets are opened and their storage
  // checked by Summaries (once each), after the links; nothing is read before.
  // under: only the links below that child of root (itself a hard link to a group).
  void SelfContained(hid_t root, const std::string& under = "") const {
    std::vector<LinkEntry> links;
    if (under.empty()
            ? H5Lvisit(root, H5_INDEX_NAME, H5_ITER_INC, CollectLink, &links) < 0
            : H5Lvisit_by_name(root, under.c_str(), H5_INDEX_NAME, H5_ITER_INC, CollectLink, &links, H5P_DEFAULT) < 0)
      Fail("/" + under, "cannot be walked", "an HDF5 group tree");
    if (!under.empty())
      for (LinkEntry& link : links) link.name = under + "/" + link.name;
    for (const LinkEntry& link : links) {
      const std::string object = "/" + link.name;
      if (link.type == H5L_TYPE_SOFT)
        Fail(object, "is a soft link to '" + Printable(LinkTarget(root, link)) + "'", kOwnObjects);
      if (link.type == H5L_TYPE_EXTERNAL) {
        if (PartLink(root, link)) continue;  // checked against the naming rule; never walked into
        Fail(object, "is an external link to '" + Printable(LinkTarget(root, link)) + "'", kOwnObjects);
      }
      if (link.type != H5L_TYPE_HARD)
        Fail(object, "is a user-defined link (type " + std::to_string(static_cast<int>(link.type)) + ")", kOwnObjects);
      if (!IsUtf8(link.name)) Fail(object, "has a name that is not UTF-8", kUtf8Names);
      // An index's summaries/<scene>: its type and storage are checked by Summaries, which opens it.
      static const std::string kSummary = "summaries/";
      if (role == FileRole::kIndex && under.empty() && link.name.rfind(kSummary, 0) == 0 &&
          link.name.find('/', kSummary.size()) == std::string::npos)
        continue;
      if (ObjType(root, link.name) == H5O_TYPE_DATASET) Storage(root, link.name, object);
    }
  }
  void Datasets(hid_t loc, const std::string& where, const Json& spec, long long height, long long width) const {
    if (!spec.contains("datasets")) return;
    for (const auto& [name, want] : spec["datasets"].items()) {
      const std::string object = where + "/" + name;
      std::vector<long long> shape;
      for (const auto& d : want["shape"])
        shape.push_back(d.is_string() ? (d == "H" ? height : width) : d.get<long long>());
      std::ostringstream form;
      form << want["dtype"].get<std::string>() << " " << Shape(shape);
      if (!Exists(loc, name)) Fail(object, "missing", "a dataset " + form.str());
      if (ObjType(loc, name) != H5O_TYPE_DATASET) Fail(object, "is not a dataset", "a dataset " + form.str());
      Id d(H5Dopen2(loc, name.c_str(), H5P_DEFAULT));
      Id type(H5Dget_type(d.id));
      Id space(H5Dget_space(d.id));
      if (!d.ok() || !type.ok() || !space.ok()) Fail(object, "cannot be opened", form.str());
      if (!TypeMatches(type.id, want["dtype"].get<std::string>()))
        Fail(object, "has type " + TypeName(type.id), form.str());
      const std::vector<hsize_t> dims = Dims(space.id);
      bool same = dims.size() == shape.size();
      for (std::size_t i = 0; same && i < dims.size(); ++i) same = dims[i] == static_cast<hsize_t>(shape[i]);
      if (shape.empty()) same = H5Sget_simple_extent_type(space.id) == H5S_SCALAR;
      if (!same) Fail(object, "has shape " + Shape(dims), form.str());
      if (want["dtype"] == "string") CheckString(d.id, false, object, LimitFor(name));
    }
  }

  static std::vector<std::string> Children(hid_t group) { return LinkNames(group); }

  // The sample's kind (the table's sample.kind): required from its version on, else the default.
  std::string Kind(hid_t sample, const std::string& where, long long version) const {
    const Json& spec = table["sample"]["kind"];
    const std::string attr_name = spec["attr"];
    const std::string object = where + " attribute '" + attr_name + "'";
    std::string kinds;
    for (const auto& [k, _] : spec["kinds"].items()) kinds += (kinds.empty() ? "" : " | ") + k;
    if (H5Aexists(sample, attr_name.c_str()) <= 0) {
      if (version < spec["required_from_version"].get<long long>()) return spec["default"];
      Fail(where, "has no attribute " + attr_name + " (schema version " + std::to_string(version) + ")",
           attr_name + " = " + kinds);
    }
    Id attr(H5Aopen(sample, attr_name.c_str(), H5P_DEFAULT));
    Id type(H5Aget_type(attr.id));
    Id space(H5Aget_space(attr.id));
    if (!attr.ok() || H5Tget_class(type.id) != H5T_STRING || H5Sget_simple_extent_type(space.id) != H5S_SCALAR)
      Fail(object, "is not a scalar string", kinds);
    const std::string kind = ReadString(attr.id, type.id, object);
    if (!spec["kinds"].contains(kind)) Fail(object, "is '" + Printable(kind) + "'", kinds);
    return kind;
  }

  void FrameSize(const std::string& where, long long w, long long h) const {
    const long long max_w = static_cast<long long>(kMaxFrameWidth), max_h = static_cast<long long>(kMaxFrameHeight);
    if (w < 1 || w > max_w || h < 1 || h > max_h)
      Fail(where, "claims a " + std::to_string(w) + " x " + std::to_string(h) + " frame",
           "width 1.." + std::to_string(max_w) + " and height 1.." + std::to_string(max_h) + " (SCHEMA.md)");
  }

  // The stored frames of recorded sequences (/frames/<key>, SCHEMA.md "Frames"), if any.
  void Frames(hid_t root) const {
    if (H5Lexists(root, "frames", H5P_DEFAULT) <= 0) return;
    Id frames(H5Gopen2(root, "frames", H5P_DEFAULT));
    FrameGroups(frames.id, "/frames");
  }
  // Every child of `group` (named `where`) a frame group of the table's `frame`.
  void FrameGroups(hid_t group, const std::string& where_group) const {
    for (const std::string& name : Children(group)) Frame(group, name, where_group + "/" + name);
  }
  // One frame group, `name` in `group` (`where` its name in messages), of the table's `frame`.
  void Frame(hid_t group, const std::string& name, const std::string& where) const {
    const Json& spec = table["frame"];
    if (ObjType(group, name) != H5O_TYPE_GROUP) Fail(where, "is not a group", "a frame group");
    Id frame(H5Gopen2(group, name.c_str(), H5P_DEFAULT));
    const Json v = Attrs(frame.id, where, spec);
    const long long w = v["width"], h = v["height"];
    FrameSize(where, w, h);
    Datasets(frame.id, where, spec, h, w);
  }

  // ClaimsCatalogueId: the two root attributes alone, each a string measured before it is read.
  bool ClaimsId(hid_t file, const std::string& id) const {
    SetVlenSize(file);
    Id root(H5Gopen2(file, "/", H5P_DEFAULT));
    if (!root.ok()) Fail("/", "cannot be opened", "an HDF5 root group");
    auto value = [&](const char* name, std::string* out) {
      const std::string object = std::string("/ attribute '") + name + "'";
      const htri_t has = H5Aexists(root.id, name);
      if (has < 0) Fail(object, "cannot be checked", "a readable root group");
      if (has == 0) return false;
      Id attr(H5Aopen(root.id, name, H5P_DEFAULT));
      Id type(attr.ok() ? H5Aget_type(attr.id) : -1);
      if (!type.ok()) Fail(object, "cannot be opened", "a string");
      if (H5Tget_class(type.id) != H5T_STRING) return false;
      *out = ReadString(attr.id, type.id, object);
      return true;
    };
    std::string schema, own;
    return value("schema", &schema) && schema == table["schema"] && value("catalogue_id", &own) && own == id;
  }

  void Run(hid_t file) const {
    SetVlenSize(file);
    Id root(H5Gopen2(file, "/", H5P_DEFAULT));
    if (!root.ok()) Fail("/", "cannot be opened", "an HDF5 root group");
    const Json& rspec = table["root"];
    // Which schema and version come first: a foreign or newer file is named as such.
    if (H5Aexists(root.id, "schema") <= 0)
      Fail("/ attribute 'schema'", "missing (not an mdreg catalogue)", "'" + table["schema"].get<std::string>() + "'");
    {
      Id attr(H5Aopen(root.id, "schema", H5P_DEFAULT));
      Id type(H5Aget_type(attr.id));
      if (H5Tget_class(type.id) != H5T_STRING ||
          ReadString(attr.id, type.id, "/ attribute 'schema'") != table["schema"])
        Fail("/ attribute 'schema'", "is not " + table["schema"].get<std::string>() + " (not an mdreg catalogue)",
             "'" + table["schema"].get<std::string>() + "'");
    }
    const Json root_values = Attrs(root.id, "/", rspec);
    const long long version = root_values["schema_version"];
    bool known = false;
    for (const auto& v : table["read_versions"]) known = known || v == version;
    if (!known)
      Fail("/ attribute 'schema_version'",
           "is " + std::to_string(version) + ", a schema version this reader does not know",
           "one of " + table["read_versions"].dump());
    if (version < kPartsVersion && index_only) return;
    if (version >= kPartsVersion) {
      if (!index_layout) Fail("/", "is a schema version 3 index", "a path to check its parts against (internal error)");
      // The parts directory is named from the catalogue's own id (SCHEMA.md "Parts"), validated
      // (a string within the limit, by Attrs above) before it names anything.
      const std::string object = "/ attribute 'catalogue_id'";
      Id attr(H5Aopen(root.id, "catalogue_id", H5P_DEFAULT));
      Id type(H5Aget_type(attr.id));
      const std::string id = ReadString(attr.id, type.id, object);
      if (!IsPartsId(id))
        Fail(object, "is '" + Printable(id) + "'",
             "1 to " + std::to_string(kMaxCatalogueIdChars) +
                 " lowercase hex digits, which name the parts directory (dataset/SCHEMA.md)");
      index_layout->SetId(id);
      Checker* self = const_cast<Checker*>(this);
      self->layout = index_layout;
      self->role = FileRole::kIndex;
    }
    RootAttributes(root.id);
    SelfContained(root.id);
    for (const auto& g : rspec["groups"]) Group(root.id, "", g.get<std::string>());
    for (const auto& g : rspec["optional_groups"])
      if (H5Lexists(root.id, g.get<std::string>().c_str(), H5P_DEFAULT) > 0) Group(root.id, "", g.get<std::string>());
    if (role == FileRole::kIndex) {
      if (H5Lexists(root.id, "frames", H5P_DEFAULT) > 0) {
        Id frames(H5Gopen2(root.id, "frames", H5P_DEFAULT));
        for (const std::string& name : Children(frames.id)) {
          if (!index_links.frames.count(name))  // every external link below the root was read above
            Fail("/frames/" + name, "is not an external link",
                 "an external link to " + layout->DirName() + "/frames.<generation>.h5 : /" + name +
                     " (dataset/SCHEMA.md)");
        }
      }
    } else {
      Frames(root.id);
    }
    Id scenes(H5Gopen2(file, "/scenes", H5P_DEFAULT));
    for (const std::string& name : Children(scenes.id)) {
      const std::string where = "/scenes/" + name;
      if (role == FileRole::kIndex) {
        // Each scene is a part, named by the rule (checked above) and checked when first read.
        if (!index_links.scenes.count(name))
          Fail(where, "is not an external link",
               "an external link to " + layout->DirName() + "/" + name + ".<generation>.h5 : / (dataset/SCHEMA.md)");
        continue;
      }
      if (ObjType(scenes.id, name) != H5O_TYPE_GROUP) Fail(where, "is not a group", "a scene group");
      Id scene(H5Gopen2(scenes.id, name.c_str(), H5P_DEFAULT));
      Scene(scene.id, where, version);
    }
    if (role == FileRole::kIndex) Summaries(root.id);  // after the scenes, which they must name
  }

  // A version-3 index's optional /summaries (SCHEMA.md "Scene summaries"): each child a scalar
  // string dataset named as a scene of /scenes, of at most max_json_bytes (its JSON is checked
  // field by field when it is read).
  // Each is opened once: SelfContained left their storage to this.
  void Summaries(hid_t root) const {
    const htri_t exists = H5Lexists(root, "summaries", H5P_DEFAULT);
    if (exists < 0) Fail("/summaries", "cannot be looked up", "an optional group");
    if (exists == 0) return;
    const char* form = "a scalar string dataset (JSON) named as a scene of /scenes (dataset/SCHEMA.md)";
    if (ObjType(root, "summaries") != H5O_TYPE_GROUP) Fail("/summaries", "is not a group", form);
    Id group(H5Gopen2(root, "summaries", H5P_DEFAULT));
    for (const std::string& name : Children(group.id)) {
      const std::string object = "/summaries/" + name;
      if (!index_links.scenes.count(name)) Fail(object, "names no scene of /scenes", form);  // all checked above
      if (ObjType(group.id, name) != H5O_TYPE_DATASET) Fail(object, "is not a dataset", form);
      Id d(H5Dopen2(group.id, name.c_str(), H5P_DEFAULT));
      Storage(d.id, object);
      Id type(H5Dget_type(d.id));
      Id space(H5Dget_space(d.id));
      if (!d.ok() || !type.ok() || !space.ok()) Fail(object, "cannot be opened", form);
      if (H5Tget_class(type.id) != H5T_STRING) Fail(object, "has type " + TypeName(type.id), form);
      if (H5Sget_simple_extent_type(space.id) != H5S_SCALAR) Fail(object, "has shape " + Shape(Dims(space.id)), form);
      CheckString(d.id, false, object, table["max_json_bytes"].get<std::uint64_t>());
      index_links.summaries.insert(name);
    }
  }

  // One scene group (`where` its name, "" for a scene part's root) with its samples.
  void Scene(hid_t scene, const std::string& where, long long version) const {
    const std::string named = where.empty() ? "/" : where;
    const Json& sspec = table["scene"];
    const Json v = Attrs(scene, named, sspec);
    const long long w = v["width"], h = v["height"];
    FrameSize(named, w, h);
    Datasets(scene, where, sspec, h, w);
    for (const auto& g : sspec["groups"]) Group(scene, where, g.get<std::string>());
    Id samples(H5Gopen2(scene, "samples", H5P_DEFAULT));
    for (const std::string& sname : Children(samples.id)) {
      const std::string swhere = where + "/samples/" + sname;
      if (ObjType(samples.id, sname) != H5O_TYPE_GROUP) Fail(swhere, "is not a group", "a sample group");
      Id sample(H5Gopen2(samples.id, sname.c_str(), H5P_DEFAULT));
      Attrs(sample.id, swhere, table["sample"]);
      Datasets(sample.id, swhere, table["sample"], h, w);
      Attrs(sample.id, swhere, table["sample"]["kind"]["kinds"][Kind(sample.id, swhere, version)]);
    }
  }

  void SetVlenSize(hid_t file) const {
    // The stored form of a variable-length string (its length and a heap address), to measure it.
    Id fcpl(H5Fget_create_plist(file));
    std::size_t address = 8, size = 8;
    if (fcpl.ok()) H5Pget_sizes(fcpl.id, &address, &size);
    t_stored_vlen_size = 4 + address + 4;
  }

  // A version-3 part: a scene (its root group is the scene) or frames (each child a frame group).
  // A frames part may hold thousands of frames: with only_key, the one frame a scene links is
  // checked (its group a hard link of the root, everything below it), not the others.
  void RunPart(hid_t file) const {
    SetVlenSize(file);
    Id root(H5Gopen2(file, "/", H5P_DEFAULT));
    if (!root.ok()) Fail("/", "cannot be opened", "an HDF5 root group");
    RootAttributes(root.id);
    if (role == FileRole::kFramesPart && !only_key.empty()) {
      const std::string where = "/" + only_key;
      H5L_info_t info;
      if (H5Lexists(root.id, only_key.c_str(), H5P_DEFAULT) <= 0 ||
          H5Lget_info(root.id, only_key.c_str(), &info, H5P_DEFAULT) < 0)
        Fail(where, "missing", "the frame group a scene links to");
      if (info.type != H5L_TYPE_HARD) Fail(where, "is not a hard link", kOwnObjects);
      if (ObjType(root.id, only_key) != H5O_TYPE_GROUP) Fail(where, "is not a group", "a frame group");
      SelfContained(root.id, only_key);  // before the group is opened
      Frame(root.id, only_key, where);
      return;
    }
    SelfContained(root.id);
    if (role == FileRole::kScenePart) {
      Scene(root.id, "", kPartsVersion);
      return;
    }
    FrameGroups(root.id, "");
  }
};

}  // namespace

namespace {
herr_t CollectName(hid_t, const char* name, const H5L_info_t*, void* names) {
  try {
    static_cast<std::vector<std::string>*>(names)->emplace_back(name);
    return 0;
  } catch (...) {
    return -1;  // nothing may unwind through HDF5's C frames
  }
}
}  // namespace

std::vector<std::string> LinkNames(hid_t group) {
  std::vector<std::string> names;
  hsize_t at = 0;
  if (H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, &at, CollectName, &names) < 0)
    throw Error("cannot list the members of an HDF5 group");
  return names;
}

void ValidateCatalogue(hid_t file, const std::string& path, PartsLayout* layout, IndexLinks* links) {
  DisableHdf5Plugins();
  Checker c;
  c.path = path;
  c.index_layout = layout;
  c.Run(file);
  if (links) *links = std::move(c.index_links);
}

bool ValidIndexId(hid_t file, const std::string& path, const std::string& index, std::string* id) {
  DisableHdf5Plugins();
  PartsLayout layout = LayoutFor(index);
  Checker c;
  c.path = path;
  c.index_layout = &layout;
  c.index_only = true;
  c.Run(file);
  if (c.role != FileRole::kIndex) return false;
  *id = layout.id;
  return true;
}

bool ClaimsCatalogueId(hid_t file, const std::string& path, const std::string& id) {
  DisableHdf5Plugins();
  Checker c;
  c.path = path;
  return c.ClaimsId(file, id);
}

void ValidateScenePart(hid_t file, const std::string& path, const PartsLayout& layout,
                       const std::function<void(const std::string&, const std::string&)>& check_frames_part) {
  DisableHdf5Plugins();
  Checker c;
  c.path = path;
  c.role = FileRole::kScenePart;
  c.layout = &layout;
  c.check_frames_part = check_frames_part;
  c.RunPart(file);
}

void ValidateFramesPart(hid_t file, const std::string& path, const std::string& key) {
  DisableHdf5Plugins();
  Checker c;
  c.path = path;
  c.role = FileRole::kFramesPart;
  c.only_key = key;
  c.RunPart(file);
}

PartsLayout LayoutFor(const std::string& index) {
  const fs::path p(index);
  PartsLayout layout;
  layout.base = (p.has_parent_path() ? p.parent_path() : fs::path(".")).string();
  return layout;
}

bool IsPartsId(const std::string& id) {
  return !id.empty() && id.size() <= kMaxCatalogueIdChars &&
         std::all_of(id.begin(), id.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string PartsLockPath(const std::string& dir, const std::string& id) {
  return (fs::path(dir) / ("." + PartsLayout::PartsDirName(id) + ".lock")).string();
}

bool ParsePartName(const std::string& file, std::string* stem, long long* generation) {
  constexpr std::string_view kExt = ".h5";
  if (file.size() < 6 || file.compare(file.size() - kExt.size(), kExt.size(), kExt) != 0) return false;
  const std::string body = file.substr(0, file.size() - kExt.size());
  const std::size_t dot = body.rfind('.');
  if (dot == std::string::npos || dot == 0 || dot + 1 == body.size()) return false;
  const std::string digits = body.substr(dot + 1), name = body.substr(0, dot);
  if (digits.size() > 15 || digits[0] == '0' ||
      !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return false;
  try {
    CheckPlainName(name, "part");
  } catch (const Error&) {
    return false;
  }
  *stem = name;
  *generation = std::stoll(digits);
  return true;
}

std::string PartName(const std::string& stem, long long generation) {
  return stem + "." + std::to_string(generation) + ".h5";
}

bool ReadExternalLink(hid_t loc, const std::string& name, ExternalLinkValue* out) {
  H5L_info_t info;
  if (H5Lget_info(loc, name.c_str(), &info, H5P_DEFAULT) < 0 || info.type != H5L_TYPE_EXTERNAL) return false;
  if (info.u.val_size == 0 || info.u.val_size > 65536) return false;
  std::vector<char> buf(info.u.val_size + 1, 0);
  if (H5Lget_val(loc, name.c_str(), buf.data(), info.u.val_size, H5P_DEFAULT) < 0) return false;
  unsigned flags = 0;
  const char* file = nullptr;
  const char* object = nullptr;
  if (H5Lunpack_elink_val(buf.data(), info.u.val_size, &flags, &file, &object) < 0 || !file || !object) return false;
  out->file = file;
  out->object = object;
  return true;
}

std::string CheckIndexLink(const std::string& path, const PartsLayout& layout, bool frames, const std::string& name,
                           const ExternalLinkValue& link) {
  const std::string object = (frames ? "/frames/" : "/scenes/") + name;
  const std::string form = "an external link to " + layout.DirName() + "/" + (frames ? std::string("frames") : name) +
                           ".<generation>.h5 : " + (frames ? "/" + name : std::string("/")) +
                           " (a part beside the index, dataset/SCHEMA.md)";
  const std::string prefix = layout.DirName() + "/";
  if (link.file.compare(0, prefix.size(), prefix) != 0)
    FailAt(path, object, "is an external link to the file '" + Printable(link.file) + "'", form);
  const std::string part = link.file.substr(prefix.size());
  std::string stem;
  long long generation = 0;
  if (!ParsePartName(part, &stem, &generation) || stem != (frames ? std::string("frames") : name))
    FailAt(path, object, "is an external link to the file '" + Printable(link.file) + "'", form);
  if (link.object != (frames ? "/" + name : std::string("/")))
    FailAt(path, object, "is an external link to the object '" + Printable(link.object) + "'", form);
  return part;
}

void CheckPartFile(const std::string& path, const std::string& object, const PartsLayout& layout,
                   const std::string& part) {
  std::error_code ec;
  // The directory too is lstat'ed: a link in its place (whose target anyone may change) is refused.
  const fs::file_status dir = fs::symlink_status(layout.dir, ec);
  if (!ec && fs::exists(dir) && !fs::is_directory(dir))
    FailAt(path, object,
           "names the part " + Printable(layout.PathOf(part)) + ", which lies in " + Printable(layout.dir) +
               ", which is not a directory",
           "a part file in " + layout.DirName() + " beside the index, a directory, not a link (dataset/SCHEMA.md)");
  const fs::file_status st = fs::symlink_status(layout.PathOf(part), ec);
  if (ec || !fs::is_regular_file(st))
    FailAt(path, object,
           "names the part " + Printable(layout.PathOf(part)) + ", which " +
               (ec || !fs::exists(st) ? "does not exist" : "is not a regular file"),
           "a part file in " + layout.DirName() + " beside the index (dataset/SCHEMA.md)");
}

void RefuseExtPrefix(const std::string& path) {
  const char* prefix = std::getenv("HDF5_EXT_PREFIX");
  if (prefix && *prefix)
    throw Error(path +
                ": HDF5_EXT_PREFIX is set, and HDF5 would look for the catalogue's parts there first; expected it "
                "unset to read a schema version 3 catalogue (dataset/SCHEMA.md)");
}

}  // namespace mdreg
