#include "terrafe/core/file_io.h"

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <fcntl.h>
#include <sstream>
#include <system_error>
#include <unistd.h>

#include "terrafe/core/error.h"

namespace terrafe {
namespace {

std::filesystem::path TempPathFor(const std::filesystem::path& path) {
  static std::atomic<unsigned> counter{0};
  auto temp = path;
  temp += ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++);
  return temp;
}

void EnsureParent(const std::filesystem::path& path) {
  const auto parent = path.parent_path();
  if (parent.empty()) return;
  std::error_code ec;
  std::filesystem::create_directories(parent, ec);
  if (ec) throw IoError("cannot create directory " + parent.string() + ": " + ec.message());
}

// errno as a person reads it ("No space left on device").
std::string ErrnoText(int error) { return std::generic_category().message(error); }

// write(2) until every byte is out; false with errno set on failure.
bool WriteAll(int fd, std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t written = ::write(fd, bytes.data(), std::min<std::size_t>(bytes.size(), std::size_t{1} << 30));
    if (written < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    if (written == 0) {
      errno = EIO;
      return false;
    }
    bytes.remove_prefix(static_cast<std::size_t>(written));
  }
  return true;
}

// Makes the rename itself durable. Some file systems cannot fsync a directory
// (EINVAL); the data is already on disk then, so that is not an error.
void SyncDirectoryOf(const std::filesystem::path& path) {
  const auto parent = path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  const int fd = ::open(parent.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  const bool synced = ::fsync(fd) == 0 || errno == EINVAL;
  const int error = errno;
  ::close(fd);
  if (!synced) throw IoError("cannot sync directory " + parent.string() + ": " + ErrnoText(error));
}

}  // namespace

AtomicFileWriter::AtomicFileWriter(std::filesystem::path path) : path_(std::move(path)) { EnsureParent(path_); }

AtomicFileWriter::~AtomicFileWriter() = default;

void AtomicFileWriter::Commit() {
  WriteFileAtomically(path_, out_.view());
  committed_ = true;
}

void WriteFileAtomically(const std::filesystem::path& path, std::string_view content) {
  EnsureParent(path);
  const auto temp = TempPathFor(path);
  int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) {
    throw IoError("cannot write " + path.string() + ": cannot create " + temp.string() + ": " + ErrnoText(errno));
  }
  // On any failure the temporary file goes and the target keeps its previous content.
  auto fail = [&](const char* what) {
    const int error = errno;
    if (fd >= 0) ::close(fd);
    ::unlink(temp.c_str());
    return IoError("cannot write " + path.string() + ": " + what + ": " + ErrnoText(error) +
                   " (the file is unchanged; nothing partial was left)");
  };
  if (!WriteAll(fd, content)) throw fail("write failed");
  if (::fsync(fd) != 0) throw fail("fsync failed");
  const int closed = ::close(fd);
  fd = -1;
  if (closed != 0) throw fail("close failed");
  if (::rename(temp.c_str(), path.c_str()) != 0) throw fail("rename failed");
  SyncDirectoryOf(path);
}

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError("cannot open " + path.string() + " for reading");
  std::ostringstream content;
  content << in.rdbuf();
  if (in.bad()) throw IoError("read of " + path.string() + " failed");
  return content.str();
}

}  // namespace terrafe
