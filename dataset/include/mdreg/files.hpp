// Small file helpers: atomic replacement, hashing, names.
#pragma once
#include <functional>
#include <string>

namespace mdreg {

// Calls write(tmp_path) and then fsyncs tmp_path and renames it to `path` (and fsyncs the
// directory), so that `path` is either the old file or the complete new one. On an exception the
// temporary file is removed and the exception is rethrown.
void AtomicWrite(const std::string& path, const std::function<void(const std::string&)>& write);
void AtomicWriteText(const std::string& path, const std::string& text);

std::string ReadText(const std::string& path);  // throws mdreg::Error naming the file
std::string Sha256File(const std::string& path);  // hex digest
void FsyncPath(const std::string& path);

// Plain names: 1..128 bytes of letters, digits and - _ . ; not "." or ".."; throws mdreg::Error
// saying what is wrong with `name` (what = "scene name", ...).
void CheckPlainName(const std::string& name, const std::string& what);

}  // namespace mdreg
