// A seeded mutation fuzzer (no libFuzzer needed) over the PCD reader and the catalogue reader:
// every input must be read or refused with mdreg::Error, never crash or throw anything else. The
// catalogue mutations include issue 23's hostile classes (links, external and virtual storage,
// filters, tiny chunks, long and NUL strings, names that are not UTF-8), each also refused alone.
// The seed is printed and taken from $MDREG_FUZZ_SEED (default 20261215); the time per target
// from $MDREG_FUZZ_SECONDS (default 10), so ctest stays bounded.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <random>

#include "catalogue_validate.hpp"  // dataset/src: the schema table
#include "mdreg/catalogue.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

std::uint64_t Seed() {
  const char* env = std::getenv("MDREG_FUZZ_SEED");
  return env && *env ? std::stoull(env) : 20261215ull;
}
double Seconds() {
  const char* env = std::getenv("MDREG_FUZZ_SECONDS");
  return env && *env ? std::stod(env) : 10.0;
}

// A small real frame: the top-left 64 x 48 of a Kinect grabber frame.
Frame SmallFrame() {
  const Frame big = LoadPcd(test::GrabberPcd(1));
  Frame f = Frame::Allocate(64, 48, big.intrinsics);
  for (int v = 0; v < 48; ++v)
    for (int u = 0; u < 64; ++u)
      for (int c = 0; c < 3; ++c) {
        f.xyz[3 * f.Index(u, v) + c] = big.Point(u + 300, v + 200)[c];
        f.rgb[3 * f.Index(u, v) + c] = big.Color(u + 300, v + 200)[c];
      }
  return f;
}

// Byte-level mutations: flips, overwrites with interesting values, inserts, deletes, truncation,
// and rewriting a decimal number of the header.
std::string Mutate(std::string s, std::mt19937_64& rng) {
  std::uniform_int_distribution<int> op(0, 6), byte(0, 255);
  const int count = 1 + static_cast<int>(rng() % 4);
  for (int k = 0; k < count && !s.empty(); ++k) {
    const std::size_t at = rng() % s.size();
    switch (op(rng)) {
      case 0:
        s[at] = static_cast<char>(s[at] ^ (1 << (rng() % 8)));
        break;
      case 1:
        s[at] = static_cast<char>(byte(rng));
        break;
      case 2:
        s.insert(at, 1 + rng() % 8, static_cast<char>(byte(rng)));
        break;
      case 3:
        s.erase(at, 1 + rng() % 16);
        break;
      case 4:
        s.resize(at);
        break;
      case 5: {
        static const char* words[] = {
            "0", "-1", "4294967296", "99999999999999999999", "nan", "inf", "0.1x", "1e308", "16383", "4097", " ", "\n"};
        s.insert(at, words[rng() % 12]);
        break;
      }
      default: {  // a header digit run replaced
        const std::size_t header_end =
            std::min(s.size(), s.find("DATA") == std::string::npos ? s.size() : s.find("DATA"));
        const std::size_t d = s.find_first_of("0123456789", rng() % std::max<std::size_t>(1, header_end));
        if (d < header_end) s.replace(d, 1, std::to_string(rng() % 100000));
      }
    }
  }
  return s;
}

TEST(Fuzz, PcdReaderOnlyEverThrowsMdregError) {
  const std::uint64_t seed = Seed();
  std::cout << "fuzz seed " << seed << " (MDREG_FUZZ_SEED)\n";
  std::mt19937_64 rng(seed);
  const std::string dir = test::TempDir("fuzzpcd");
  const Frame f = SmallFrame();
  std::vector<std::string> corpus;
  for (auto format : {PcdFormat::kBinaryCompressed, PcdFormat::kBinary, PcdFormat::kAscii}) {
    SavePcd(f, dir + "/seed.pcd", format);
    corpus.push_back(ReadText(dir + "/seed.pcd"));
  }
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(Seconds());
  std::size_t runs = 0, refused = 0;
  while (std::chrono::steady_clock::now() < until) {
    const std::string input = Mutate(corpus[runs % corpus.size()], rng);
    const std::string path = dir + "/m.pcd";
    WriteFileChecked(path, input);
    try {
      LoadPcd(path);
    } catch (const Error&) {
      ++refused;
    } catch (const std::exception& e) {
      FAIL() << "seed " << seed << " run " << runs << ": not an mdreg::Error: " << e.what();
    }
    ++runs;
  }
  std::cout << runs << " PCD inputs, " << refused << " refused\n";
  EXPECT_GT(runs, 100u);
  fs::remove_all(dir);
}

const char* const kFuzzObjects[] = {"/scenes/s/intrinsics",
                                    "/scenes/s/K",
                                    "/scenes/s/T_b_from_a",
                                    "/scenes/s/meta_json",
                                    "/scenes/s/A/rgb",
                                    "/scenes/s/A/xyz",
                                    "/scenes/s/B/xyz",
                                    "/scenes/s/samples/rot_+010.00/xyz",
                                    "/scenes/s/samples/rot_+010.00/image_mask",
                                    "/scenes/s/samples/rot_+010.00/H_sample_from_a",
                                    "/scenes/s/samples/rot_+010.00/T_sample_from_a",
                                    "/scenes/s/samples/rot_+010.00/rgb"};
const char* const kFuzzGroups[] = {"/", "/scenes/s", "/scenes/s/samples/rot_+010.00"};

// The hostile classes of issue 23 (a catalogue names only itself, bombs, strings), applied to
// object `k` of kFuzzObjects (group `k` of kFuzzGroups for the attribute ones); `dir` holds the
// files an external link or external storage points to. Returns what it did, for messages.
std::string HostileMutation(hid_t file, int op, int k, const std::string& dir) {
  const char* name = kFuzzObjects[k % 12];
  const char* group = kFuzzGroups[k % 3];
  const hsize_t dims[3] = {48, 64, 3};
  auto replace_with = [&](hid_t dcpl, hid_t type) {
    if (H5Lexists(file, name, H5P_DEFAULT) > 0) H5Ldelete(file, name, H5P_DEFAULT);
    const hid_t space = H5Screate_simple(3, dims, nullptr);
    const hid_t d = H5Dcreate2(file, name, type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    H5Sclose(space);
    return d;
  };
  auto string_attr = [&](const char* attr, const std::string& value, bool variable) {
    const hid_t g = H5Oopen(file, group, H5P_DEFAULT);
    if (H5Aexists(g, attr) > 0) H5Adelete(g, attr);
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, variable ? H5T_VARIABLE : value.size());
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(g, attr, type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* text = value.c_str();
    H5Awrite(a, type, variable ? static_cast<const void*>(&text) : value.data());
    H5Aclose(a);
    H5Sclose(space);
    H5Tclose(type);
    H5Oclose(g);
  };
  switch (op) {
    case 0:  // a soft link in place of an object (dangling or not)
      if (H5Lexists(file, name, H5P_DEFAULT) > 0) H5Ldelete(file, name, H5P_DEFAULT);
      H5Lcreate_soft(k % 2 ? "/nowhere" : "/scenes/s/B/rgb", file, name, H5P_DEFAULT, H5P_DEFAULT);
      return std::string("soft link at ") + name;
    case 1: {  // an external link to another catalogue's object
      const std::string victim = dir + "/victim.h5";
      if (H5Lexists(file, name, H5P_DEFAULT) > 0) H5Ldelete(file, name, H5P_DEFAULT);
      H5Lcreate_external(victim.c_str(), "/scenes/s/B/rgb", file, name, H5P_DEFAULT, H5P_DEFAULT);
      return std::string("external link at ") + name;
    }
    case 2: {  // external raw storage: any local file read as data
      const std::string secret = dir + "/secret.bin";
      WriteFileChecked(secret, std::string(48 * 64 * 3 * 8, 'x'));
      const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
      H5Pset_external(dcpl, secret.c_str(), 0, 48 * 64 * 3 * 8);
      const hid_t d = replace_with(dcpl, H5T_STD_U8LE);
      if (d >= 0) H5Dclose(d);
      H5Pclose(dcpl);
      return std::string("external storage at ") + name;
    }
    case 3: {  // a filter that is not built in, its chunk written as if it had run
      const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
      H5Pset_chunk(dcpl, 3, dims);
      H5Pset_filter(dcpl, 40001, H5Z_FLAG_OPTIONAL, 0, nullptr);
      const hid_t d = replace_with(dcpl, H5T_STD_U8LE);
      const std::vector<char> chunk(48 * 64 * 3, 1);
      const hsize_t offset[3] = {0, 0, 0};
      if (d >= 0) H5Dwrite_chunk(d, H5P_DEFAULT, 0, offset, chunk.size(), chunk.data());
      if (d >= 0) H5Dclose(d);
      H5Pclose(dcpl);
      return std::string("filter 40001 at ") + name;
    }
    case 4: {  // the chunk-count bomb: (1, 1, 1) chunks, deflated
      const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
      const hsize_t one[3] = {1, 1, 1};
      H5Pset_chunk(dcpl, 3, one);
      H5Pset_deflate(dcpl, 1);
      const hid_t d = replace_with(dcpl, H5T_IEEE_F32LE);
      const std::vector<float> values(48 * 64 * 3, 1.0f);
      if (d >= 0) H5Dwrite(d, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
      if (d >= 0) H5Dclose(d);
      H5Pclose(dcpl);
      return std::string("(1, 1, 1) chunks at ") + name;
    }
    case 5:  // a string beyond the limit, variable-length (its length is in the heap)
      string_attr(k % 3 == 0 ? "catalogue_id" : "gt", std::string(1 << 20, 'x'), true);
      return std::string("1 MiB string attribute on ") + group;
    case 6:  // "exact\0junk", fixed-length
      string_attr(k % 3 == 0 ? "schema" : "gt", std::string("exact\0junk", 10), false);
      return std::string("NUL inside a string on ") + group;
    default: {  // a name that is not UTF-8
      const std::string bad = std::string(k % 3 == 2 ? "/scenes/s/samples/" : "/scenes/") + "bad\xff";
      const hid_t g = H5Gcreate2(file, bad.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (g >= 0) H5Gclose(g);
      return "a group named " + Printable(bad);
    }
  }
}
constexpr int kHostileMutations = 8;

// Structure-aware mutations of a catalogue through the HDF5 API (random bytes mostly hit pixel
// chunks, or crash libhdf5 itself, which is not ours to fix): objects deleted, replaced by others of
// random rank, shape and type, attributes retyped or set to absurd values, and the hostile classes
// of HostileMutation.
void MutateCatalogue(const std::string& path, std::mt19937_64& rng) {
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(file, 0);
  static const char* attrs[] = {
      "schema_version",      "width",  "height",      "static", "gt", "b_origin", "rotation_deg",
      "reference_angle_deg", "schema", "catalogue_id"};
  const int count = 1 + static_cast<int>(rng() % 3);
  for (int k = 0; k < count; ++k) {
    const int op = static_cast<int>(rng() % 6);
    if (op >= 4) {
      HostileMutation(file, static_cast<int>(rng() % kHostileMutations), static_cast<int>(rng() % 12),
                      fs::path(path).parent_path().string());
      continue;
    }
    if (op <= 1) {  // replace a dataset by one of random rank, shape, type
      const char* name = kFuzzObjects[rng() % 12];
      if (H5Lexists(file, name, H5P_DEFAULT) > 0) H5Ldelete(file, name, H5P_DEFAULT);
      if (op == 1) continue;  // deleted only
      const int rank = static_cast<int>(rng() % 5);
      hsize_t dims[4];
      for (int i = 0; i < rank; ++i) dims[i] = (rng() % 3 == 0) ? 30000 : 1 + rng() % 70;
      const hid_t types[] = {H5T_IEEE_F64LE, H5T_IEEE_F32LE, H5T_STD_U8LE, H5T_STD_I64LE, H5T_IEEE_F64BE};
      const hid_t space = rank ? H5Screate_simple(rank, dims, nullptr) : H5Screate(H5S_SCALAR);
      const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
      if (rank) {  // chunked, so that a declared 30000 x 30000 costs nothing on disk
        hsize_t chunk[4];
        for (int i = 0; i < rank; ++i) chunk[i] = std::min<hsize_t>(dims[i], 16);
        H5Pset_chunk(dcpl, rank, chunk);
      }
      const hid_t d = H5Dcreate2(file, name, types[rng() % 5], space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
      if (d >= 0) H5Dclose(d);
      H5Pclose(dcpl);
      H5Sclose(space);
    } else {  // an attribute retyped or set to an absurd value
      const hid_t g = H5Oopen(file, kFuzzGroups[rng() % 3], H5P_DEFAULT);
      const char* a = attrs[rng() % 10];
      if (H5Aexists(g, a) > 0) H5Adelete(g, a);
      if (op == 2) {
        const double values[] = {1.5, -1, 30000, 1e300, 0, 2};
        const double v = values[rng() % 6];
        const hid_t space = H5Screate(H5S_SCALAR);
        const bool as_int = rng() % 2;
        const hid_t at = H5Acreate2(g, a, as_int ? H5T_STD_I64LE : H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT);
        const long long iv = static_cast<long long>(std::max(-1e18, std::min(1e18, v)));
        H5Awrite(at, as_int ? H5T_NATIVE_LLONG : H5T_NATIVE_DOUBLE, as_int ? static_cast<const void*>(&iv) : &v);
        H5Aclose(at);
        H5Sclose(space);
      }
      H5Oclose(g);
    }
  }
  ASSERT_GE(H5Fclose(file), 0);
}

void ReadEverything(const std::string& path) {
  const Catalogue cat = Catalogue::Open(path);
  cat.attributes();
  for (const std::string& s : cat.Scenes()) {
    cat.LoadScene(s, true);
    for (const SampleInfo& info : cat.Samples(s)) cat.LoadSample(info.scene, info.name);
  }
}

void WriteBaseCatalogue(const std::string& base) {
  SceneRecord scene;
  scene.name = "s";
  scene.a = scene.b = SmallFrame();
  scene.b_origin = "synthesized";
  SampleRecord sample;
  sample.scene = "s";
  sample.name = SampleName(10);
  sample.rotation_deg = sample.reference_angle_deg = 10;
  sample.T_sample_from_a = RotationAboutOpticalAxis(10);
  sample.H_sample_from_a = HomographyFromRotation(scene.a.intrinsics, 10);
  sample.frame = RotateFrame(scene.b, 10, &sample.image_mask);
  // One file (schema version 2): the fuzz mutates and copies it as a file. Version 3's links are
  // tested in tests/python/test_catalogue_parts.py and tests/dataset/dataset_writers_test.sh.
  const test::OneFileCatalogues one_file;
  CatalogueEditor editor(base);
  editor.AddScene(scene);
  editor.AddSample(sample);
  editor.Commit();
}

TEST(Fuzz, CatalogueReaderOnlyEverThrowsMdregError) {
  const std::uint64_t seed = Seed();
  std::cout << "fuzz seed " << seed << " (MDREG_FUZZ_SEED)\n";
  std::mt19937_64 rng(seed);
  const std::string dir = test::TempDir("fuzzcat");
  const std::string base = dir + "/base.h5";
  WriteBaseCatalogue(base);
  fs::copy_file(base, dir + "/victim.h5");
  ReadEverything(base);  // the unmutated file reads
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(Seconds());
  std::size_t runs = 0, refused = 0;
  while (std::chrono::steady_clock::now() < until) {
    const std::string path = dir + "/m.h5";
    fs::copy_file(base, path, fs::copy_options::overwrite_existing);
    MutateCatalogue(path, rng);
    try {
      ReadEverything(path);
    } catch (const Error& e) {
      ++refused;
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    } catch (const std::exception& e) {
      FAIL() << "seed " << seed << " run " << runs << ": not an mdreg::Error: " << e.what();
    }
    ++runs;
  }
  std::cout << runs << " catalogues, " << refused << " refused\n";
  EXPECT_GT(runs, 20u);
  fs::remove_all(dir);
}

// Every hostile class, on every object it applies to, is refused by the reader naming the file,
// and by a writer before it copies or touches anything (issue 23).
TEST(Fuzz, HostileLinksStorageAndStringsAreRefused) {
  const std::string dir = test::TempDir("hostilecat");
  const std::string base = dir + "/base.h5";
  WriteBaseCatalogue(base);
  fs::copy_file(base, dir + "/victim.h5");
  const std::string victim_bytes = ReadText(dir + "/victim.h5");
  for (int op = 0; op < kHostileMutations; ++op)
    for (int k = 0; k < 12; ++k) {
      const std::string path = dir + "/m.h5";
      fs::copy_file(base, path, fs::copy_options::overwrite_existing);
      const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      ASSERT_GE(file, 0);
      const std::string what = HostileMutation(file, op, k, dir);
      ASSERT_GE(H5Fclose(file), 0);
      try {
        ReadEverything(path);
        ADD_FAILURE() << what << ": read without an error";
      } catch (const Error& e) {
        EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << what << ": " << e.what();
      }
      EXPECT_THROW(CatalogueEditor editor(path), Error) << what;
    }
  EXPECT_EQ(ReadText(dir + "/victim.h5"), victim_bytes);  // nothing wrote through a link
  fs::remove_all(dir);
}

// Once a catalogue is opened, HDF5 loads no plugin in this process, whatever HDF5_PLUGIN_PATH says.
TEST(Plugins, LoadingIsOffOnceACatalogueIsOpened) {
  const std::string dir = test::TempDir("plugins");
  WriteBaseCatalogue(dir + "/c.h5");
  H5PLset_loading_state(H5PL_ALL_PLUGIN);
  Catalogue::Open(dir + "/c.h5");
  unsigned mask = 1;
  ASSERT_GE(H5PLget_loading_state(&mask), 0);
  EXPECT_EQ(mask, 0u);
  fs::remove_all(dir);
}

// The table Python reads states the same frame limit as the C++ readers.
TEST(SchemaTable, AgreesWithTheCppLimits) {
  const Json& t = CatalogueSchemaTable();
  EXPECT_EQ(t["max_width"].get<std::size_t>(), kMaxFrameWidth);
  EXPECT_EQ(t["max_height"].get<std::size_t>(), kMaxFrameHeight);
  EXPECT_EQ(t["schema"], kCatalogueSchema);
  EXPECT_EQ(t["schema_version"], kCatalogueVersion);
  std::vector<int> read;
  for (int v = kOldestCatalogueVersion; v <= kCatalogueVersion; ++v) read.push_back(v);
  EXPECT_EQ(t["read_versions"].get<std::vector<int>>(), read);
}

}  // namespace
}  // namespace mdreg
