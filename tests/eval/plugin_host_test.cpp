// Plugins in worker processes (eval/src/plugin_host): the AKAZE plugin gives the same bits through
// its worker as loaded in-process, on a real frame; a worker that crashes, exits or hangs fails
// that call with the reason and the next call runs on a fresh worker; an interruption ends a
// hanging call at once; requests and results cross the socket unchanged.
#include <dlfcn.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <thread>

#include "mdreg/error.hpp"
#include "mdreg/pcd_io.hpp"
#include "plugin_host/supervisor.hpp"
#include "test_data.hpp"

namespace mdreg {
namespace {

using Clock = std::chrono::steady_clock;

// What a plugin registers, loaded into this process (as mdreg did before it ran plugins apart).
class InProcess final : public DescriptorRegistrar {
 public:
  explicit InProcess(const std::string& path) {
    void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    EXPECT_NE(handle, nullptr) << ::dlerror();
    auto reg = reinterpret_cast<void (*)(DescriptorRegistrar*)>(::dlsym(handle, "mdreg_register_descriptors"));
    reg(this);
  }
  void Add2D(const std::string&, std::shared_ptr<const Descriptor2D> d) override { d2.push_back(d); }
  void Add3D(const std::string&, std::shared_ptr<const Descriptor3D> d) override { d3.push_back(d); }
  std::vector<std::shared_ptr<const Descriptor2D>> d2;
  std::vector<std::shared_ptr<const Descriptor3D>> d3;
};

std::shared_ptr<plugin::Workers> WorkersOf(const std::string& lib) {
  return std::make_shared<plugin::Workers>(std::vector<std::string>{plugin::WorkerExecutable(), lib}, lib);
}

void ExpectSame(const Features2DOut& a, const Features2DOut& b) {
  ASSERT_EQ(a.keypoints.size(), b.keypoints.size());
  ASSERT_GT(a.keypoints.size(), 100u);
  EXPECT_EQ(std::memcmp(a.keypoints.data(), b.keypoints.data(), a.keypoints.size() * sizeof(Keypoint2D)), 0);
  EXPECT_EQ(a.norm, b.norm);
  EXPECT_EQ(a.dims, b.dims);
  EXPECT_EQ(a.u8, b.u8);
  EXPECT_EQ(a.f32.size(), b.f32.size());
}

struct Scene {
  Frame frame = LoadPcd(test::GrabberPcd(1));
  std::vector<std::uint8_t> mask;
  Image2D Image(bool masked) {
    Image2D im;
    im.width = frame.width;
    im.height = frame.height;
    im.rgb = frame.rgb.data();
    mask.assign(frame.Pixels(), 0);
    for (std::size_t i = 0; i < frame.Pixels(); ++i) mask[i] = frame.IsValid(i) ? 1 : 0;
    im.mask = masked ? mask.data() : nullptr;
    return im;
  }
};

TEST(PluginHost, AkazeThroughItsWorkerGivesTheSameBitsAsInProcess) {
  const std::string lib = MDREG_AKAZE_PLUGIN;
  InProcess local(lib);
  ASSERT_EQ(local.d2.size(), 1u);
  auto workers = WorkersOf(lib);
  const plugin::Message announced = workers->Start(60);
  ASSERT_EQ(announced.size(), 1u);
  EXPECT_EQ(announced[0]["name"], "AKAZE");
  EXPECT_EQ(announced[0]["modality"], "2D");
  auto remote = plugin::RemoteDescriptor2D(workers, 0, "AKAZE", 60);
  Scene s;
  for (bool masked : {false, true}) ExpectSame(local.d2[0]->Compute(s.Image(masked)), remote->Compute(s.Image(masked)));
}

TEST(PluginHost, RequestsAndResultsCrossUnchanged) {
  std::vector<float> frame_xyz(2 * 3 * 3), xyz(4 * 3), normals(4 * 3);
  std::vector<std::uint8_t> frame_rgb(2 * 3 * 3, 7), rgb(4 * 3, 9);
  for (std::size_t i = 0; i < frame_xyz.size(); ++i) frame_xyz[i] = i == 4 ? std::nanf("") : 0.1f * i;
  for (std::size_t i = 0; i < xyz.size(); ++i) xyz[i] = normals[i] = -1.5f * i;
  std::vector<int> kp = {0, 3};
  Cloud3D c;
  c.width = 3;
  c.height = 2;
  c.frame_xyz = frame_xyz.data();
  c.frame_rgb = frame_rgb.data();
  c.points = 4;
  c.xyz = xyz.data();
  c.normals = normals.data();
  c.rgb = rgb.data();
  c.keypoints = 2;
  c.keypoint_indices = kp.data();
  c.leaf_size_m = 0.005;
  c.descriptor_radius_m = 0.05;
  const std::vector<std::uint8_t> frame = plugin::EncodeFrame(plugin::EncodeRequest(1, c));
  const plugin::Message back = plugin::DecodeBody({frame.begin() + 8, frame.end()});
  ASSERT_EQ(plugin::FrameLength(frame.data()), frame.size() - 8);
  const plugin::Request3D r = plugin::DecodeRequest3D(back);
  EXPECT_EQ(back["index"], 1);
  EXPECT_EQ(std::memcmp(r.view.frame_xyz, frame_xyz.data(), frame_xyz.size() * 4), 0);  // NaN too
  EXPECT_EQ(r.xyz, xyz);
  EXPECT_EQ(r.keypoint_indices, kp);
  EXPECT_EQ(r.view.leaf_size_m, 0.005);
  Descriptors3DOut out;
  out.dims = 3;
  out.data = {1, std::nanf(""), 3, 4, 5, 6};
  const Descriptors3DOut got = plugin::DecodeDescriptors3D(plugin::EncodeResult(out));
  EXPECT_EQ(got.dims, 3);
  EXPECT_EQ(std::memcmp(got.data.data(), out.data.data(), 6 * 4), 0);
  // A short array is refused, not read past.
  plugin::Message bad = back;
  bad["xyz"] = plugin::Message::binary({1, 2, 3, 4});
  EXPECT_THROW(plugin::DecodeRequest3D(bad), std::runtime_error);
}

// The bad plugins misbehave on the calls listed in MDREG_BAD_PLUGIN_CALLS, counted in a directory
// (the workers inherit the environment).
class ChosenCalls {
 public:
  explicit ChosenCalls(const std::string& calls) : dir_(test::TempDir("bad-plugin")) {
    ::setenv("MDREG_BAD_PLUGIN_DIR", dir_.c_str(), 1);
    ::setenv("MDREG_BAD_PLUGIN_CALLS", calls.c_str(), 1);
  }
  ~ChosenCalls() {
    ::unsetenv("MDREG_BAD_PLUGIN_DIR");
    std::filesystem::remove_all(dir_);
  }

 private:
  std::string dir_;
};

std::string FailureOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no failure)";
}

TEST(PluginHost, ACrashOrExitFailsThatCallAndTheNextRunsOnAFreshWorker) {
  Scene s;
  for (const auto& [mode, reason] :
       std::vector<std::pair<std::string, std::string>>{{"segv", "plugin SEGV crashed (signal 11 SIGSEGV)"},
                                                        {"abort", "plugin ABORT crashed (signal 6 SIGABRT)"},
                                                        {"exit0", "plugin EXIT0 exited with status 0"}}) {
    ChosenCalls calls("2");
    std::string name = mode == "exit0" ? "EXIT0" : mode == "segv" ? "SEGV" : "ABORT";
    auto workers = WorkersOf(std::string(MDREG_TEST_PLUGIN_LIB_DIR) + "/libmdreg_bad_" + mode + "_plugin.so");
    auto d = plugin::RemoteDescriptor2D(workers, 0, name, 60);
    const Features2DOut first = d->Compute(s.Image(false));
    EXPECT_EQ(FailureOf([&] { d->Compute(s.Image(false)); }), reason) << mode;
    const Features2DOut third = d->Compute(s.Image(false));
    ExpectSame(first, third);
  }
}

TEST(PluginHost, AHangingCallTimesOutAndTheNextRuns) {
  Scene s;
  ChosenCalls calls("1");
  auto workers = WorkersOf(std::string(MDREG_TEST_PLUGIN_LIB_DIR) + "/libmdreg_bad_hang_plugin.so");
  auto d = plugin::RemoteDescriptor2D(workers, 0, "HANG", 1.5);
  const auto t0 = Clock::now();
  EXPECT_EQ(FailureOf([&] { d->Compute(s.Image(false)); }),
            "plugin HANG timed out after 1.5 s (run.plugin_timeout_s); its worker was killed");
  const double took = std::chrono::duration<double>(Clock::now() - t0).count();
  EXPECT_GE(took, 1.5);
  EXPECT_LT(took, 5);
  EXPECT_GT(d->Compute(s.Image(false)).keypoints.size(), 100u);
}

// The interruption is for the process's life: checked in a child process (a death test).
void InterruptAHangingCall() {
  Scene s;
  ChosenCalls calls("all");
  auto workers = WorkersOf(std::string(MDREG_TEST_PLUGIN_LIB_DIR) + "/libmdreg_bad_hang_plugin.so");
  auto d = plugin::RemoteDescriptor2D(workers, 0, "HANG", 600);
  std::thread interrupt([] {
    std::this_thread::sleep_for(std::chrono::seconds(2));
    plugin::Interrupt();
  });
  const auto t0 = Clock::now();
  const std::string reason = FailureOf([&] { d->Compute(s.Image(false)); });
  const double took = std::chrono::duration<double>(Clock::now() - t0).count();
  interrupt.join();
  const std::string later = FailureOf([&] { d->Compute(s.Image(false)); });
  const bool ok = reason == "plugin HANG: cut short, the run was interrupted (TERM or INT)" && took < 3 &&
                  later == "plugin HANG: not run, the run was interrupted (TERM or INT)" &&
                  plugin::InterruptedCalls() == 2;
  std::fprintf(stderr, "reason '%s' after %.2f s; later '%s'; %llu interrupted\n", reason.c_str(), took, later.c_str(),
               static_cast<unsigned long long>(plugin::InterruptedCalls()));
  std::exit(ok ? 0 : 1);
}

TEST(PluginHost, AnInterruptionEndsAHangingCallAtOnceAndRefusesLaterOnes) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(InterruptAHangingCall(), ::testing::ExitedWithCode(0), "");
}

TEST(PluginHost, AWorkerThatIsNoneIsRefusedWithItsEnding) {
  plugin::Workers exits({"/bin/true"}, "true");
  EXPECT_EQ(FailureOf([&] { exits.Start(10); }), "plugin exited with status 0 while loading");
  plugin::Workers sleeps({"/bin/sleep", "100"}, "sleep");
  EXPECT_EQ(FailureOf([&] { sleeps.Start(0.5); }), "plugin timed out while loading (0.5 s)");
  plugin::Workers missing({"/nonexistent/worker"}, "missing");
  EXPECT_NE(FailureOf([&] { missing.Start(10); }).find("cannot start /nonexistent/worker"), std::string::npos);
  auto workers = WorkersOf(MDREG_WRONG_VERSION_PLUGIN);
  EXPECT_NE(FailureOf([&] { workers->Start(10); }).find("plugin built against descriptor interface version"),
            std::string::npos);
}

}  // namespace
}  // namespace mdreg
