#include "mdreg/files.hpp"

#include <fcntl.h>
#include <openssl/evp.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>
#include <vector>

#include "mdreg/error.hpp"

namespace fs = std::filesystem;

namespace mdreg {

namespace {
fs::path DirOf(const fs::path& p) { return p.has_parent_path() ? p.parent_path() : fs::path("."); }
}  // namespace

std::string ResolveLinks(const std::string& path) {
  fs::path p(path);
  for (int hops = 0; hops < 40; ++hops) {
    std::error_code ec;
    if (!fs::is_symlink(fs::symlink_status(p, ec))) return p.string();
    const fs::path link = fs::read_symlink(p, ec);
    if (ec) throw Error(path + ": cannot read the symbolic link " + p.string() + ": " + ec.message());
    p = link.is_absolute() ? link : DirOf(p) / link;
  }
  throw Error(path + ": too many levels of symbolic links");
}

std::string TempNameBeside(const std::string& target) {
  static std::atomic<unsigned> counter{0};
  const fs::path t(target);
  return (DirOf(t) /
          ("." + t.filename().string() + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++)))
      .string();
}

bool IsTempName(const std::string& name, const std::string& target) {
  std::size_t tail = 0;
  if (!target.empty()) {
    const std::string prefix = "." + target + ".tmp-";
    if (name.compare(0, prefix.size(), prefix) != 0) return false;
    tail = prefix.size();
  } else {
    const std::size_t at = name.rfind(".tmp-");
    if (name.size() < 2 || name[0] != '.' || at == std::string::npos) return false;
    tail = at + 5;
  }
  const std::size_t dash = name.find('-', tail);
  auto digits = [&](std::size_t from, std::size_t to) {
    return to > from &&
           std::all_of(name.begin() + from, name.begin() + to, [](char c) { return c >= '0' && c <= '9'; });
  };
  return dash != std::string::npos && digits(tail, dash) && digits(dash + 1, name.size());
}

void FsyncPath(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw Error(path + ": cannot open to sync: " + std::strerror(errno));
  int rc = ::fsync(fd);
  int err = errno;
  ::close(fd);
  // Directories on some file systems refuse fsync with EINVAL; the rename is still durable enough.
  if (rc != 0 && err != EINVAL) throw Error(path + ": fsync failed: " + std::strerror(err));
}

void AtomicWrite(const std::string& path, const std::function<void(const std::string&)>& write) {
  const fs::path target(ResolveLinks(path));
  const fs::path dir = DirOf(target);
  const std::string shown = target.string() == path ? path : path + " (-> " + target.string() + ")";
  if (!fs::is_directory(dir)) throw Error(shown + ": directory " + dir.string() + " does not exist");
  if (::access(dir.c_str(), W_OK) != 0) throw Error(shown + ": directory " + dir.string() + " is not writable");
  const std::string tmp = TempNameBeside(target.string());
  try {
    write(tmp);
    FsyncPath(tmp);
    fs::rename(tmp, target);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
  FsyncPath(dir.string());
}

void WriteFileChecked(const std::string& path, const std::string& bytes, const std::string& shown) {
  const std::string name = shown.empty() ? path : shown;
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(name + ": cannot create: " + std::strerror(errno));
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : ENOSPC;
      ::close(fd);
      throw Error(name + ": write failed after " + std::to_string(done) + " of " + std::to_string(bytes.size()) +
                  " bytes: " + std::strerror(err) + " (disk full or file size limit?)");
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0 && errno != EINVAL) {
    const int err = errno;
    ::close(fd);
    throw Error(name + ": fsync failed: " + std::strerror(err));
  }
  if (::close(fd) != 0) throw Error(name + ": close failed: " + std::strerror(errno));
}

void AtomicWriteText(const std::string& path, const std::string& text) {
  AtomicWrite(path, [&](const std::string& tmp) { WriteFileChecked(tmp, text, path); });
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot read: " + (fs::exists(path) ? std::strerror(errno) : "no such file"));
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

namespace {
// SHA-256 (OpenSSL) of what `feed` hands to its callback, as hex.
template <class Feed>
std::string Sha256Of(Feed&& feed) {
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  feed([&](const char* data, std::size_t n) { EVP_DigestUpdate(ctx, data, n); });
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx, md, &len);
  EVP_MD_CTX_free(ctx);
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out += hex[md[i] >> 4];
    out += hex[md[i] & 15];
  }
  return out;
}
}  // namespace

std::string Sha256File(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot read for hashing");
  return Sha256Of([&](auto&& update) {
    std::vector<char> buf(1 << 16);
    while (in) {
      in.read(buf.data(), buf.size());
      update(buf.data(), static_cast<std::size_t>(in.gcount()));
    }
  });
}

std::string Sha256Text(const std::string& text) {
  return Sha256Of([&](auto&& update) { update(text.data(), text.size()); });
}

std::string LockPathFor(const std::string& target) {
  const fs::path t(ResolveLinks(target));
  return (DirOf(t) / ("." + t.filename().string() + ".lock")).string();
}

FileLock::FileLock(const std::string& lock_path, double timeout_s, const std::string& what) : path_(lock_path) {
  fd_ = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(lock_path + ": cannot create the lock file of " + what + ": " + std::strerror(errno));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(std::max(0.0, timeout_s));
  bool said = false;
  while (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    if (err != EWOULDBLOCK && err != EINTR) {
      ::close(fd_);
      throw Error(lock_path + ": cannot lock " + what + ": " + std::strerror(err));
    }
    if (std::chrono::steady_clock::now() >= deadline) {
      ::close(fd_);
      throw Error(what + " is being written by another process (lock " + lock_path + " still held after " +
                  std::to_string(static_cast<int>(timeout_s)) + " s); nothing was changed, try again later");
    }
    if (!said) {
      std::cerr << "waiting for another writer of " << what << " to finish (lock " << lock_path << ", up to "
                << timeout_s << " s)\n";
      said = true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

FileLock::~FileLock() {
  if (fd_ >= 0) ::close(fd_);  // closing the descriptor releases the flock
}

std::string Printable(const std::string& text) {
  std::string out;
  static const char* hex = "0123456789abcdef";
  for (unsigned char c : text) {
    if (c >= 32 && c < 127) {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
  }
  return out;
}

void CheckPlainName(const std::string& name, const std::string& what) {
  if (name.empty()) throw Error(what + " is empty");
  if (name.size() > 128) throw Error(what + " '" + Printable(name.substr(0, 32)) + "...' is longer than 128 bytes");
  if (name == "." || name == "..") throw Error(what + " '" + name + "' is not a plain name");
  for (unsigned char c : name) {
    bool ok = std::isalnum(c) || c == '-' || c == '_' || c == '.';
    if (!ok)
      throw Error(what + " '" + Printable(name) + "' contains '" + Printable(std::string(1, static_cast<char>(c))) +
                  "': only letters, digits, '-', '_' and '.' are allowed");
  }
}

}  // namespace mdreg
