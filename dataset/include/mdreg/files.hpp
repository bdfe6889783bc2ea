// Small file helpers: checked atomic replacement, writer locks, hashing, names.
#pragma once
#include <functional>
#include <string>

namespace mdreg {

// Follows symbolic links (up to 40) to the file they name, which need not exist yet; a path that
// is not a link is returned unchanged. Writers edit this target, so a link stays a link.
std::string ResolveLinks(const std::string& path);

// A unique hidden temporary name beside `target`: <dir>/.<name>.tmp-<pid>-<n>.
std::string TempNameBeside(const std::string& target);
// Whether the file name `name` has TempNameBeside's form, ".<target>.tmp-<pid>-<n>": of the file
// name `target` when one is given, of any target otherwise.
bool IsTempName(const std::string& name, const std::string& target = "");

// Calls write(tmp_path) and then fsyncs tmp_path and renames it over the target of `path` (links
// followed), and fsyncs the directory, so that the target is either the old file or the complete
// new one. On any exception the temporary file is removed and the exception is rethrown.
void AtomicWrite(const std::string& path, const std::function<void(const std::string&)>& write);
void AtomicWriteText(const std::string& path, const std::string& text);

// Writes `bytes` to a new file `path` (truncated) with write(2), then fsync and close, every
// return value checked: throws mdreg::Error naming the file, or `shown` if given (the target of a
// temporary file), so that a full disk is reported, not hidden.
void WriteFileChecked(const std::string& path, const std::string& bytes, const std::string& shown = "");

std::string ReadText(const std::string& path);    // throws mdreg::Error naming the file
std::string Sha256File(const std::string& path);  // hex digest
std::string Sha256Text(const std::string& text);  // hex digest of the bytes
void FsyncPath(const std::string& path);

// An exclusive advisory lock (flock) on `lock_path`, created if missing and never removed (removing
// a lock file races with the next writer). Waits up to timeout_s, saying once on stderr that it
// waits and for what; throws mdreg::Error naming the lock file when the time is up. Released
// when destroyed (and by the kernel when the process dies, so a killed writer never blocks).
class FileLock {
 public:
  FileLock(const std::string& lock_path, double timeout_s, const std::string& what);
  ~FileLock();
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
};

// The lock file of a writer of `target` (links resolved first): <dir>/.<name>.lock.
std::string LockPathFor(const std::string& target);

// Plain names: 1..128 bytes of letters, digits and - _ . ; not "." or ".."; throws mdreg::Error
// saying what is wrong with `name` (what = "scene name", ...).
void CheckPlainName(const std::string& name, const std::string& what);

// `text` with every byte outside printable ASCII shown as \xNN (hex), for error messages.
std::string Printable(const std::string& text);

}  // namespace mdreg
