#include "terrafe/core/folder_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <sstream>
#include <system_error>
#include <thread>
#include <utility>

namespace terrafe {
namespace {

std::string ErrnoText(int error) { return std::error_code(error, std::generic_category()).message(); }

// This process's command line from /proc (arguments joined by spaces), or "?".
std::string CommandLine() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::string raw((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  while (!raw.empty() && raw.back() == '\0') raw.pop_back();
  for (char& c : raw) {
    if (c == '\0' || c == '\n') c = ' ';
  }
  return raw.empty() ? "?" : raw;
}

std::string HostName() {
  char name[256] = {};
  if (::gethostname(name, sizeof(name) - 1) != 0) return "?";
  return name;
}

// The holder named in the lock file behind fd (pid 0 when the file is empty or unreadable).
FolderLockHolder ReadHolder(int fd) {
  std::string text;
  char buffer[4096];
  for (off_t offset = 0;;) {
    const ssize_t n = ::pread(fd, buffer, sizeof(buffer), offset);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    text.append(buffer, static_cast<std::size_t>(n));
    offset += n;
  }
  FolderLockHolder holder;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    const auto space = line.find(' ');
    if (space == std::string::npos) continue;
    const std::string key = line.substr(0, space), value = line.substr(space + 1);
    if (key == "pid") {
      try {
        holder.pid = std::stol(value);
      } catch (const std::exception&) {
        holder.pid = 0;
      }
    } else if (key == "host") {
      holder.host = value;
    } else if (key == "command") {
      holder.command = value;
    }
  }
  return holder;
}

std::string Describe(const std::filesystem::path& folder, const FolderLockHolder& h) {
  std::string who = h.pid > 0 ? "pid " + std::to_string(h.pid) : std::string("pid not known yet");
  if (!h.host.empty()) who += " on " + h.host;
  if (!h.command.empty()) who += ": " + h.command;
  return folder.string() + " is in use by another terrafe run (" + who +
         "); wait for it to finish or use another folder";
}

void WriteAll(int fd, const std::string& text, const std::filesystem::path& file) {
  if (::ftruncate(fd, 0) != 0) throw IoError("cannot write " + file.string() + ": " + ErrnoText(errno));
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::pwrite(fd, text.data() + done, text.size() - done, static_cast<off_t>(done));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw IoError("cannot write " + file.string() + ": " + ErrnoText(errno));
    done += static_cast<std::size_t>(n);
  }
}

}  // namespace

FolderLockedError::FolderLockedError(const std::filesystem::path& folder, FolderLockHolder holder)
    : Error(Describe(folder, holder)), holder_(std::move(holder)) {}

FolderLock::FolderLock(const std::filesystem::path& folder) : folder_(folder) {
  std::error_code ec;
  std::filesystem::create_directories(folder_, ec);
  if (ec) throw IoError("cannot create directory " + folder_.string() + ": " + ec.message());
  const std::filesystem::path file = folder_ / kFileName;
  fd_ = ::open(file.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw IoError("cannot open lock file " + file.string() + ": " + ErrnoText(errno));
  // The holder writes its name just after it locks: a refusal that finds the file still
  // empty looks again for a moment (and tries the lock again: it may have been released).
  constexpr int kAttempts = 50;
  for (int attempt = 0;; ++attempt) {
    if (::flock(fd_, LOCK_EX | LOCK_NB) == 0) {
      held_ = true;
      break;
    }
    const int error = errno;
    if (error == EINTR) continue;
    if (error != EWOULDBLOCK) {
      Release();
      throw IoError("cannot lock " + file.string() + ": " + ErrnoText(error));
    }
    FolderLockHolder holder = ReadHolder(fd_);
    if (holder.pid > 0 || attempt + 1 >= kAttempts) {
      Release();
      throw FolderLockedError(folder_, std::move(holder));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  try {
    WriteAll(fd_, "pid " + std::to_string(::getpid()) + "\nhost " + HostName() + "\ncommand " + CommandLine() + "\n",
             file);
  } catch (...) {
    Release();
    throw;
  }
}

FolderLock::~FolderLock() { Release(); }

FolderLock::FolderLock(FolderLock&& other) noexcept
    : folder_(std::move(other.folder_)), fd_(std::exchange(other.fd_, -1)), held_(std::exchange(other.held_, false)) {}

FolderLock& FolderLock::operator=(FolderLock&& other) noexcept {
  if (this != &other) {
    Release();
    folder_ = std::move(other.folder_);
    fd_ = std::exchange(other.fd_, -1);
    held_ = std::exchange(other.held_, false);
  }
  return *this;
}

void FolderLock::Release() noexcept {
  if (fd_ < 0) return;
  // Emptied only by the holder (a refused opener must not erase the holder's name).
  if (held_) {
    [[maybe_unused]] const int ignored = ::ftruncate(fd_, 0);
    ::flock(fd_, LOCK_UN);
  }
  ::close(fd_);
  fd_ = -1;
  held_ = false;
}

}  // namespace terrafe
