// The catalogue's structure checked against the schema table before anything is read. HDF5's C
// API is used for the checks: they look only at types and dataspaces, never at the data.
#include "catalogue_validate.hpp"

#include <sstream>
#include <vector>

#include "mdreg/catalogue_schema_json.hpp"  // generated from dataset/schema/catalogue.json
#include "mdreg/error.hpp"
#include "mdreg/frame.hpp"
#include "mdreg/files.hpp"

namespace mdreg {

const Json& CatalogueSchemaTable() {
  static const Json table = Json::parse(kCatalogueSchemaJson);
  return table;
}

namespace {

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

struct Checker {
  std::string path;
  const Json& table = CatalogueSchemaTable();

  [[noreturn]] void Fail(const std::string& object, const std::string& problem, const std::string& expected) const {
    throw Error(path + ": " + Printable(object) + ": " + problem + "; expected " + expected);
  }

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
    if (H5Oget_info_by_name(loc, name.c_str(), &info, H5P_DEFAULT) < 0) return H5O_TYPE_UNKNOWN;
    return info.type;
  }

  void Group(hid_t loc, const std::string& where, const std::string& name) const {
    if (!Exists(loc, name)) Fail(where + "/" + name, "missing", "a group");
    if (ObjType(loc, name) != H5O_TYPE_GROUP) Fail(where + "/" + name, "is not a group", "a group");
  }

  std::string ReadString(hid_t attr, hid_t type, const std::string& object) const {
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
    if (size > 4096) Fail(object, "is a string of " + std::to_string(size) + " bytes", "at most 4096");
    std::vector<char> buf(size + 1, 0);
    Id mem(H5Tcopy(type));
    if (H5Aread(attr, mem.id, buf.data()) < 0) Fail(object, "cannot be read", "a string");
    return std::string(buf.data());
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
    }
  }

  static std::vector<std::string> Children(hid_t group) {
    std::vector<std::string> names;
    H5G_info_t info;
    if (H5Gget_info(group, &info) < 0) return names;
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      const ssize_t n = H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
      if (n < 0) continue;
      std::string name(static_cast<std::size_t>(n) + 1, '\0');
      H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
      name.resize(static_cast<std::size_t>(n));
      names.push_back(name);
    }
    return names;
  }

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

  void Run(hid_t file) const {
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
    for (const auto& g : rspec["groups"]) Group(root.id, "", g.get<std::string>());
    Id scenes(H5Gopen2(file, "/scenes", H5P_DEFAULT));
    const long long max_w = static_cast<long long>(kMaxFrameWidth), max_h = static_cast<long long>(kMaxFrameHeight);
    for (const std::string& name : Children(scenes.id)) {
      const std::string where = "/scenes/" + name;
      if (ObjType(scenes.id, name) != H5O_TYPE_GROUP) Fail(where, "is not a group", "a scene group");
      Id scene(H5Gopen2(scenes.id, name.c_str(), H5P_DEFAULT));
      const Json& sspec = table["scene"];
      const Json v = Attrs(scene.id, where, sspec);
      const long long w = v["width"], h = v["height"];
      if (w < 1 || w > max_w || h < 1 || h > max_h)
        Fail(where, "claims a " + std::to_string(w) + " x " + std::to_string(h) + " frame",
             "width 1.." + std::to_string(max_w) + " and height 1.." + std::to_string(max_h) + " (SCHEMA.md)");
      Datasets(scene.id, where, sspec, h, w);
      for (const auto& g : sspec["groups"]) Group(scene.id, where, g.get<std::string>());
      Id samples(H5Gopen2(scene.id, "samples", H5P_DEFAULT));
      for (const std::string& sname : Children(samples.id)) {
        const std::string swhere = where + "/samples/" + sname;
        if (ObjType(samples.id, sname) != H5O_TYPE_GROUP) Fail(swhere, "is not a group", "a sample group");
        Id sample(H5Gopen2(samples.id, sname.c_str(), H5P_DEFAULT));
        Attrs(sample.id, swhere, table["sample"]);
        Datasets(sample.id, swhere, table["sample"], h, w);
        Attrs(sample.id, swhere, table["sample"]["kind"]["kinds"][Kind(sample.id, swhere, version)]);
      }
    }
  }
};

}  // namespace

void ValidateCatalogue(hid_t file, const std::string& path) {
  Checker c;
  c.path = path;
  c.Run(file);
}

}  // namespace mdreg
