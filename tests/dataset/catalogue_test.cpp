// The catalogue returns exactly what was written, and an uncommitted edit changes nothing.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "mdreg/catalogue.hpp"
#include "mdreg/commands.hpp"
#include "mdreg/error.hpp"
#include "mdreg/files.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace fs = std::filesystem;

namespace mdreg {
namespace {

bool BitEqual(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

SceneRecord MilkScene() {
  SceneRecord s;
  s.name = "milk";
  s.a = LoadPcd(test::MilkPcd());
  s.b = SynthesizeKinectB(s.a, KinectNoiseOptions{});
  s.b_origin = "synthesized";
  s.meta = Json{{"note", "test"}};
  return s;
}

// A real pair as an older mdreg wrote it (no pair sample, its rotation samples of kind "rotation"),
// then `pair-samples`: B becomes a sample of its own, stored once, scored in SE(3) by its kind.
TEST(Catalogue, PairSampleIsTheCapturedBStoredOnce) {
  const std::string dir = test::TempDir("pair");
  const std::string path = dir + "/c.h5";
  SceneRecord pair;
  pair.name = "pair12";
  pair.a = LoadPcd(test::GrabberPcd(1));
  pair.b = LoadPcd(test::GrabberPcd(2));
  pair.b_origin = "captured";
  pair.gt = GroundTruth::kEstimated;
  pair.is_static = false;
  pair.T_b_from_a = RotationAboutOpticalAxis(0.3);
  pair.T_b_from_a.topRightCorner<3, 1>() << 0.004, -0.002, 0.003;
  SampleRecord old;  // what rotate wrote on a moving scene before the pair kinds
  old.scene = pair.name;
  old.rotation_deg = 10;
  old.name = SampleName(10);
  old.gt = pair.gt;
  old.T_sample_from_a = RotationAboutOpticalAxis(10) * pair.T_b_from_a;
  old.H_sample_from_a = HomographyFromRigid(pair.a.intrinsics, old.T_sample_from_a);
  old.reference_angle_deg = AngleFromRigidDeg(old.T_sample_from_a);
  old.frame = RotateFrame(pair.b, 10, &old.image_mask);
  ASSERT_EQ(old.kind, SampleKind::kRotation);
  {
    CatalogueEditor editor(path);
    editor.AddScene(pair);
    editor.AddScene(MilkScene());
    editor.AddSample(old);
    editor.Commit();
  }
  ASSERT_EQ(Catalogue::Open(path).Samples("pair12").at(0).kind, SampleKind::kPairRotation)
      << "a rotated B of a moving scene is not in-plane, whatever kind its writer gave it";
  const auto bytes_before = Catalogue::Open(path).StoredBytes();  // version 3: index and parts
  ASSERT_GT(bytes_before, 2'000'000u);  // so that a copy of B (about 2.5 MB compressed) would show

  EXPECT_THROW(PairSamples(path, {"milk"}, {}), Error);  // a synthesized B is no observation
  const PairSamplesResult r = PairSamples(path, {}, {});
  EXPECT_EQ(r.written, std::vector<std::string>{"pair12/pair"});
  EXPECT_EQ(r.skipped.size(), 1u);
  EXPECT_LT(Catalogue::Open(path).StoredBytes() - bytes_before, 200'000u) << "B's pixels were stored a second time";

  const Catalogue cat = Catalogue::Open(path);
  const std::vector<SampleInfo> infos = cat.Samples("pair12");
  ASSERT_EQ(infos.size(), 2u);
  EXPECT_EQ(infos[0].name, "rot_+010.00");  // rotation samples first, then the pair sample
  EXPECT_EQ(infos[1].name, "pair");
  EXPECT_EQ(infos[1].kind, SampleKind::kPair);
  EXPECT_FALSE(IsInPlane(infos[1].kind));
  const SampleRecord s = cat.LoadSample("pair12/pair");
  const SceneRecord back = cat.LoadScene("pair12");
  EXPECT_EQ(s.gt, GroundTruth::kEstimated);
  EXPECT_TRUE(s.T_sample_from_a == pair.T_b_from_a);
  EXPECT_TRUE(s.H_sample_from_a.array().isNaN().all());
  EXPECT_TRUE(std::isnan(s.rotation_deg) && std::isnan(s.reference_angle_deg));
  EXPECT_EQ(s.frame.rgb, back.b.rgb);
  EXPECT_TRUE(BitEqual(s.frame.xyz, back.b.xyz));
  EXPECT_EQ(std::count(s.image_mask.begin(), s.image_mask.end(), 1), static_cast<long>(s.frame.Pixels()));
  const VerifyResult v = Verify(path);
  EXPECT_TRUE(v.ok()) << (v.problems.empty() ? "" : v.problems.front());

  const PairSamplesResult again = PairSamples(path, {}, {});  // kept, not rewritten
  EXPECT_TRUE(again.written.empty());
  EXPECT_EQ(again.existing, std::vector<std::string>{"pair12/pair"});
  fs::remove_all(dir);
}

TEST(Catalogue, ReadsBackExactlyWhatWasWritten) {
  const std::string dir = test::TempDir("cat");
  const std::string path = dir + "/c.h5";
  const SceneRecord scene = MilkScene();
  SampleRecord sample;
  sample.scene = "milk";
  sample.rotation_deg = 15;
  sample.name = SampleName(15);
  sample.reference_angle_deg = 15;
  sample.T_sample_from_a = RotationAboutOpticalAxis(15);
  sample.H_sample_from_a = HomographyFromRotation(scene.a.intrinsics, 15);
  sample.frame = RotateFrame(scene.b, 15, &sample.image_mask);
  {
    CatalogueEditor editor(path);
    editor.AddScene(scene);
    editor.AddSample(sample);
    editor.Commit();
  }
  const Catalogue cat = Catalogue::Open(path);
  EXPECT_EQ(cat.Scenes(), std::vector<std::string>{"milk"});
  const SceneRecord back = cat.LoadScene("milk");
  EXPECT_EQ(back.a.rgb, scene.a.rgb);
  EXPECT_TRUE(BitEqual(back.a.xyz, scene.a.xyz));
  EXPECT_TRUE(BitEqual(back.b.xyz, scene.b.xyz));
  EXPECT_EQ(back.b_origin, "synthesized");
  EXPECT_EQ(back.meta["note"], "test");
  // A only (what the evaluator reads): A's pixels, B's size and intrinsics without its pixels.
  const SceneRecord a_only = cat.LoadScene("milk", SceneFrames::kA);
  EXPECT_EQ(a_only.a.rgb, scene.a.rgb);
  EXPECT_TRUE(BitEqual(a_only.a.xyz, scene.a.xyz));
  EXPECT_TRUE(a_only.b.xyz.empty() && a_only.b.rgb.empty());
  EXPECT_EQ(a_only.b.width, scene.b.width);
  EXPECT_EQ(a_only.b.height, scene.b.height);
  EXPECT_EQ(a_only.b.intrinsics.fx, scene.b.intrinsics.fx);
  EXPECT_TRUE(a_only.T_b_from_a.isApprox(back.T_b_from_a, 0));
  EXPECT_EQ(a_only.meta, back.meta);
  const SceneRecord none = cat.LoadScene("milk", SceneFrames::kNone);
  EXPECT_TRUE(none.a.xyz.empty() && none.b.xyz.empty());
  EXPECT_EQ(none.a.width, scene.a.width);
  const auto samples = cat.Samples();
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_EQ(samples[0].Id(), "milk/rot_+015.00");
  const SampleRecord s = cat.LoadSample("milk/rot_+015.00");
  EXPECT_TRUE(BitEqual(s.frame.xyz, sample.frame.xyz));
  EXPECT_EQ(s.frame.rgb, sample.frame.rgb);
  EXPECT_EQ(s.image_mask, sample.image_mask);
  EXPECT_TRUE(s.T_sample_from_a.isApprox(sample.T_sample_from_a, 0));
  EXPECT_TRUE(s.H_sample_from_a.isApprox(sample.H_sample_from_a, 0));
  EXPECT_FALSE(cat.attributes().value("catalogue_id", "").empty());
  fs::remove_all(dir);
}

TEST(Catalogue, UncommittedEditsLeaveTheCatalogueAsItWas) {
  const std::string dir = test::TempDir("cat2");
  const std::string path = dir + "/c.h5";
  {
    CatalogueEditor editor(path);
    editor.AddScene(MilkScene());
    editor.Commit();
  }
  const std::string before = Sha256File(path);
  {
    CatalogueEditor editor(path);
    SceneRecord other = MilkScene();
    other.name = "other";
    editor.AddScene(other);
    EXPECT_THROW(editor.AddScene(other), Error);  // exists
  }                                               // no Commit
  EXPECT_EQ(Sha256File(path), before);
  std::size_t files = 0;
  for (auto& e : fs::directory_iterator(dir)) {  // the writers' lock files stay, by design
    const std::string name = e.path().filename().string();
    files += e.is_regular_file() && name != ".c.h5.lock" && name.find(".parts.lock") == std::string::npos;
  }
  EXPECT_EQ(files, 1u) << "the editor's temporary copy was not removed";
  fs::remove_all(dir);
}

TEST(Catalogue, RefusesWhatIsNotACatalogue) {
  const std::string dir = test::TempDir("cat3");
  EXPECT_THROW(Catalogue::Open(dir + "/missing.h5"), Error);
  AtomicWriteText(dir + "/text.h5", "not hdf5");
  try {
    Catalogue::Open(dir + "/text.h5");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not an HDF5 file"), std::string::npos) << e.what();
  }
  EXPECT_THROW(CatalogueEditor editor(dir + "/text.h5"), Error);
  EXPECT_EQ(ReadText(dir + "/text.h5"), "not hdf5");
  SceneRecord bad = MilkScene();
  bad.name = "../escape";
  CatalogueEditor editor(dir + "/c.h5");
  EXPECT_THROW(editor.AddScene(bad), Error);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mdreg
