// View as a library function (mdreg/commands.hpp), on the shared Kinect frames: the same samples as
// `mdreg-dataset view` with the same arguments, progress per sample, a stop keeps exactly the
// samples done, a stop while drawing poses writes nothing, and bad arguments are refused naming
// them with the catalogue left byte for byte as it was.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "catalogue_compare.hpp"
#include "mdreg/catalogue.hpp"
#include "mdreg/commands.hpp"
#include "mdreg/error.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A catalogue with a synthesized scene (milk, B = A with Kinect noise, seed 1) and a captured
// one (grabber, two real frames: B rendered with its own noise), built once.
class ViewCommand : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    ::setenv("MDREG_CATALOGUE_VERSION", "2", 1);  // one file: the tests copy it under other names
    dir_ = new std::string(test::TempDir("view-command"));
    IngestOptions synth;
    synth.synthesize_b = SynthesizeB::kKinect;
    synth.noise.random_seed = 1;
    Ingest(Base(), {{"milk", test::MilkPcd(), "", ""}}, synth);
    IngestOptions captured;
    captured.intrinsics = "fit";
    Ingest(Base(), {{"grabber", test::GrabberPcd(1), test::GrabberPcd(2), ""}}, captured);
  }
  static void TearDownTestSuite() {
    ::unsetenv("MDREG_CATALOGUE_VERSION");
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string Base() { return *dir_ + "/base.h5"; }
  static std::string Copy(const std::string& name) {
    const std::string path = *dir_ + "/" + name + ".h5";
    fs::copy_file(Base(), path, fs::copy_options::overwrite_existing);
    return path;
  }
  static int Cli(const std::string& args) {
    const std::string cmd = test::BinDir() + "/mdreg-dataset view --quiet " + args + " >" + *dir_ + "/log 2>&1";
    return std::system(cmd.c_str());
  }
  // Two grid poses; the CLI's --yaw -10,10 --tz 0.1 --noise-seed 7.
  static ViewOptions TwoPoses() {
    ViewOptions o;
    o.poses.yaw_deg = {-10, 10};
    o.poses.tz_m = {0.1};
    o.sample.noise.random_seed = 7;
    return o;
  }
  static std::string* dir_;
};
std::string* ViewCommand::dir_ = nullptr;

TEST_F(ViewCommand, LibraryWritesWhatTheCommandLineWrites) {
  const std::string lib = Copy("lib"), cli = Copy("cli");
  std::vector<std::pair<std::size_t, std::size_t>> seen;
  const ViewResult r = View(lib, {}, TwoPoses(), [&](std::size_t done, std::size_t total) {
    seen.emplace_back(done, total);
    return true;
  });
  ASSERT_EQ(Cli("--catalogue " + cli + " --yaw -10,10 --tz 0.1 --noise-seed 7"), 0) << ReadBytes(*dir_ + "/log");
  test::ExpectSameCatalogue(lib, cli);
  EXPECT_TRUE(r.completed);
  EXPECT_EQ(r.planned, 4u);
  const std::string a = "_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.100";
  EXPECT_EQ(r.samples, (std::vector<std::string>{"grabber/view_y-10.0" + a, "grabber/view_y+10.0" + a,
                                                 "milk/view_y-10.0" + a, "milk/view_y+10.0" + a}));
  EXPECT_EQ(seen, (std::vector<std::pair<std::size_t, std::size_t>>{{1, 4}, {2, 4}, {3, 4}, {4, 4}}));
  ASSERT_EQ(r.scenes.size(), 2u);
  EXPECT_EQ(r.scenes[0].b_origin, "captured");
  EXPECT_FALSE(r.scenes[0].noise_added);
  EXPECT_EQ(r.scenes[1].b_origin, "synthesized");
  EXPECT_TRUE(r.scenes[1].noise_added);
  const Catalogue c = Catalogue::Open(lib);
  ASSERT_EQ(r.overlaps.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    const SampleRecord s = c.LoadSample(r.samples[i]);
    EXPECT_EQ(r.overlaps[i], s.overlap) << s.Id();
    EXPECT_EQ(r.scenes[i / 2].pivot_z_m, s.pivot_z_m) << s.Id();
    EXPECT_GT(s.overlap, 0.5) << s.Id();
  }
  EXPECT_TRUE(Verify(lib).ok());
}

TEST_F(ViewCommand, StopAfterTheFirstSampleKeepsItAndNothingElse) {
  const std::string stopped = Copy("stopped"), first = Copy("first");
  const ViewResult r = View(stopped, {"milk"}, TwoPoses(), [](std::size_t done, std::size_t) { return done < 1; });
  EXPECT_FALSE(r.completed);
  EXPECT_EQ(r.samples, (std::vector<std::string>{"milk/view_y-10.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.100"}));
  EXPECT_EQ(r.planned, 2u);
  // What is kept is what a run of that one pose writes, and the rest is as before.
  ViewOptions one = TwoPoses();
  one.poses.yaw_deg = {-10};
  EXPECT_TRUE(View(first, {"milk"}, one).completed);
  test::ExpectSameCatalogue(stopped, first);
}

TEST_F(ViewCommand, StopWhileDrawingPosesWritesNothing) {
  const std::string path = Copy("drawing");
  const std::string before = ReadBytes(path);
  ViewOptions o;
  o.poses.random_count = 100000;  // 7 distinct poses exist within 0.1 deg and 0 m
  o.poses.max_angle_deg = 0.1;
  o.poses.max_translation_m = 0;
  std::size_t asked = 0;
  const ViewResult r = View(path, {}, o, [&](std::size_t done, std::size_t total) {
    EXPECT_EQ(done, 0u);
    EXPECT_EQ(total, 100000u);
    return ++asked < 2;
  });
  EXPECT_FALSE(r.completed);
  EXPECT_EQ(r.planned, 0u);
  EXPECT_TRUE(r.samples.empty());
  EXPECT_EQ(asked, 2u);
  EXPECT_TRUE(ReadBytes(path) == before) << "catalogue changed";
}

TEST_F(ViewCommand, BadArgumentsAreRefusedNamingThem) {
  const std::string path = Copy("bad");
  ASSERT_TRUE(View(path, {"milk"}, TwoPoses()).completed);
  const std::string before = ReadBytes(path);
  auto refused = [&](const std::vector<std::string>& scenes, const ViewOptions& o, const std::string& needle) {
    try {
      View(path, scenes, o);
      ADD_FAILURE() << "accepted; expected an error with " << needle;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
    EXPECT_TRUE(ReadBytes(path) == before) << "catalogue changed (" << needle << ")";
  };
  ViewOptions o = TwoPoses();
  refused({"milk"}, o, "milk/view_y-10.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.100 already exists (use --replace");
  refused({"nope"}, o, "no scene 'nope' in " + path);
  o.threads = 0;
  refused({}, o, "--threads must be >= 1");
  o = TwoPoses();
  o.lock_timeout_s = -1;
  refused({}, o, "--lock-timeout must be within");
  o = TwoPoses();
  o.sample.render.max_triangle_px = 1;
  refused({}, o, "max_triangle_px must be >= 1.5");
  o = TwoPoses();
  o.poses.yaw_deg = {-10, -10};
  refused({}, o, "is given twice");
  ViewConfig config;
  config.yaw = "10,x";
  EXPECT_THROW(config.Check(), Error);
  try {
    config.Apply(&o);
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--yaw (view.yaw) '10,x'"), std::string::npos) << e.what();
  }
  // With replace the samples are made again, to the byte.
  o = TwoPoses();
  o.replace = true;
  EXPECT_EQ(View(path, {"milk"}, o).samples.size(), 2u);
  const std::string again = Copy("again");
  ASSERT_TRUE(View(again, {"milk"}, TwoPoses()).completed);
  test::ExpectSameCatalogue(path, again);
}

}  // namespace
}  // namespace mdreg
