// mdreg-plugin-worker LIBRARY: the process that runs a C++ descriptor plugin for mdreg
// (eval/PLUGINS.md "What a failing plugin costs"). It loads the library, checks its interface
// version, collects what it registers, announces it on fd 3 and answers Compute requests there
// (plugin_host/protocol.hpp). mdreg starts it; it is not meant to be run by hand.
#include <dlfcn.h>

#include <cstdio>
#include <stdexcept>
#include <string>

#include "plugin_host/protocol.hpp"

namespace {

using mdreg::plugin::Served;

class Collector final : public mdreg::DescriptorRegistrar {
 public:
  void Add2D(const std::string& name, std::shared_ptr<const mdreg::Descriptor2D> d) override {
    if (!d) throw std::runtime_error("plugin descriptor " + name + " is null");
    served.push_back({name, std::move(d), nullptr});
  }
  void Add3D(const std::string& name, std::shared_ptr<const mdreg::Descriptor3D> d) override {
    if (!d) throw std::runtime_error("plugin descriptor " + name + " is null");
    served.push_back({name, nullptr, std::move(d)});
  }
  std::vector<Served> served;
};

}  // namespace

int main(int argc, char** argv) {
  const int fd = mdreg::plugin::kWorkerFd;
  if (argc != 2) {
    std::fprintf(stderr, "usage: mdreg-plugin-worker LIBRARY (started by mdreg, with its socket on fd 3)\n");
    return 2;
  }
  const std::string path = argv[1];
  // RTLD_LOCAL: the plugin's symbols stay its own. The handle stays open for the process's life:
  // the descriptors live in it.
  void* handle = ::dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle) return mdreg::plugin::ServeError(fd, std::string("cannot load plugin: ") + ::dlerror());
  using VersionFn = int (*)();
  using RegisterFn = void (*)(mdreg::DescriptorRegistrar*);
  auto version = reinterpret_cast<VersionFn>(::dlsym(handle, "mdreg_descriptor_api_version"));
  auto reg = reinterpret_cast<RegisterFn>(::dlsym(handle, "mdreg_register_descriptors"));
  if (!version || !reg)
    return mdreg::plugin::ServeError(fd,
                                     "not an mdreg descriptor plugin (no mdreg_descriptor_api_version / "
                                     "mdreg_register_descriptors: define it with MDREG_DESCRIPTOR_PLUGIN, see "
                                     "eval/PLUGINS.md)");
  const int v = version();
  if (v != mdreg::kDescriptorApiVersion)
    return mdreg::plugin::ServeError(fd, "plugin built against descriptor interface version " + std::to_string(v) +
                                             "; this mdreg speaks version " +
                                             std::to_string(mdreg::kDescriptorApiVersion) +
                                             " (rebuild the plugin against this mdreg's mdreg/descriptor.hpp)");
  Collector collector;
  try {
    reg(&collector);
  } catch (const std::exception& e) {
    return mdreg::plugin::ServeError(fd, std::string("plugin registration failed: ") + e.what());
  }
  if (collector.served.empty()) return mdreg::plugin::ServeError(fd, "plugin registered no descriptor");
  return mdreg::plugin::Serve(fd, collector.served);
}
