// --config FILE and --dump-config for one mdreg-dataset subcommand, over the options struct's
// fields (mdreg/fields.hpp) under [section], in mdreg-eval's TOML layout. Order: defaults, then
// the file, then the flags given on the command line (the command line wins). Strict: an unknown
// key, a wrong type or an out-of-range value is an error naming the file and the key.
#pragma once
#include <CLI/CLI.hpp>

#include <algorithm>
#include <deque>
#include <functional>
#include <iostream>
#include <string>

#include "mdreg/error.hpp"
#include "mdreg/fields.hpp"

namespace mdreg {

template <class T>
class SubcommandConfig {
 public:
  // check: throws mdreg::Error for a bad configuration (default: T::Check).
  SubcommandConfig(
      CLI::App* sub, std::string section, T* options,
      std::function<void(const T&)> check = [](const T& o) { o.Check(); })
      : sub_(sub), section_(std::move(section)), options_(options), check_(std::move(check)) {
    sub_->add_option("--config", path_,
                     "configuration file (TOML, or JSON by extension) mirroring --dump-config; "
                     "flags given on the command line win");
    sub_->add_flag("--dump-config", dump_, "print the effective configuration (TOML) and exit");
  }

  // An option whose value is the field `key` ("section.field"); the default shown is the struct's.
  // A vector field takes repeated values, split at `delimiter` unless it is 0.
  CLI::Option* Flag(const std::string& flag, const std::string& key, const std::string& help, char delimiter = ',') {
    Entry& e = Add(flag, key);
    CLI::Option* o = e.list ? sub_->add_option(flag, e.items, help) : sub_->add_option(flag, e.text, help);
    if (e.list && delimiter) o->delimiter(delimiter);
    const char* types[] = {"TEXT", "BOOL", "FLOAT", "INT"};
    o->type_name(types[static_cast<int>(e.kind)]);
    return o->default_str(Current(key));
  }
  // A flag that sets the bool field `key` to true.
  CLI::Option* Switch(const std::string& flag, const std::string& key, const std::string& help) {
    Entry& e = Add(flag, key);
    e.text = "true";
    return sub_->add_flag(flag, e.on, help);
  }
  // --KEY (without the section) for every field that has no flag of its own; call it last.
  void AddFieldFlags() {
    for (const std::string& key : FieldKeys(*options_, section_)) {
      bool named = false;
      for (const Entry& e : entries_) named = named || e.key == key;
      if (named) continue;
      const std::string flag = "--" + key.substr(section_.size() + 1);
      if (sub_->get_option_no_throw(flag)) continue;  // a flag of its own, outside the registry
      Flag(flag, key, "config " + key)->group("Configuration fields (see --dump-config)");
    }
  }

  // After parsing: applies the file and the flags given, checks. True when --dump-config was
  // asked: the configuration has been printed and the command should exit 0.
  // `after_flags` applies flags that are not one field (e.g. MIN:MAX ranges).
  bool Resolve(const std::function<void(T&)>& after_flags = {}) {
    if (!path_.empty()) {
      ApplyConfigFile(*options_, section_, path_, "mdreg-dataset " + sub_->get_name() + " --dump-config");
      try {
        check_(*options_);
      } catch (const Error& e) {
        throw Error(path_ + ": " + e.what());
      }
    }
    for (const Entry& e : entries_) {
      if (sub_->count(e.flag) == 0) continue;
      try {
        if (e.list) {
          Json items = Json::array();
          for (const std::string& item : e.items) items.push_back(ParseFieldText(e.kind, false, item, e.key));
          SetField(*options_, section_, e.key, items);
        } else {
          SetFieldText(*options_, section_, e.key, e.text);
        }
      } catch (const Error& err) {
        throw Error(e.flag + ": " + err.what());
      }
    }
    if (after_flags) after_flags(*options_);
    check_(*options_);
    if (dump_) std::cout << ToToml(*options_, section_);
    return dump_;
  }

 private:
  struct Entry {
    std::string flag, key, text;
    bool list = false;  // a vector field: values repeated or comma-separated
    TextKind kind = TextKind::kString;
    std::vector<std::string> items;  // its values
    bool on = false;
  };
  Entry& Add(const std::string& flag, const std::string& key) {
    const std::vector<std::string> keys = FieldKeys(*options_, section_);
    if (std::find(keys.begin(), keys.end(), key) == keys.end()) throw Error("no configuration key " + key);  // a bug
    Entry e;
    e.flag = flag;
    e.key = key;
    ForEachField(*options_, section_, [&](const std::string& k, const auto& v) {
      using V = std::decay_t<decltype(v)>;
      if (k != key) return;
      e.list = IsVector<V>::value;
      e.kind = TextKindOf<V>();
    });
    entries_.push_back(e);
    return entries_.back();
  }
  // The default of `key` as command-line text.
  std::string Current(const std::string& key) {
    std::string text;
    ForEachField(*options_, section_, [&](const std::string& k, const auto& v) {
      if (k != key) return;
      const Json j = FieldToJson(v);
      if (j.is_string())
        text = j.get<std::string>();
      else if (j.is_array()) {
        for (std::size_t i = 0; i < j.size(); ++i) text += (i ? "," : "") + j[i].dump();
      } else
        text = j.dump();
    });
    return text;
  }

  CLI::App* sub_;
  std::string section_;
  T* options_;
  std::function<void(const T&)> check_;
  std::string path_;
  bool dump_ = false;
  std::deque<Entry> entries_;  // stable addresses: CLI11 writes into them
};

}  // namespace mdreg
