// `mdreg-eval register` (register_cli.cpp): its options and its run.
#pragma once
#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace mdreg {

struct RegisterCommand {
  CLI::App* app = nullptr;
  std::string a, b, measures, pose_from, config_path, seed_key = "register";
  std::vector<double> intrinsics;
  bool fit_intrinsics = false, json = false, quiet = false;
  std::vector<std::string> sets, plugins;
  std::string seed;  // as text: run.random_seed's own parser refuses -1 and overflow by name
  int threads = 2;
};

void AddRegisterCommand(CLI::App& app, RegisterCommand* cmd);
// The exit status: 0 registered, 3 not registered; throws mdreg::Error on bad input.
int RunRegister(const RegisterCommand& cmd);

}  // namespace mdreg
