#include "terrafe/core/file_io.h"

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <new>
#include <sstream>
#include <sys/stat.h>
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

namespace {

// An open file descriptor for reading, closed on scope exit.
class ReadDescriptor {
 public:
  explicit ReadDescriptor(const std::filesystem::path& path) : path_(path) {
    do {
      fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    } while (fd_ < 0 && errno == EINTR);
    if (fd_ < 0) throw IoError("cannot open " + path.string() + " for reading: " + std::strerror(errno));
  }
  ~ReadDescriptor() { ::close(fd_); }
  ReadDescriptor(const ReadDescriptor&) = delete;
  ReadDescriptor& operator=(const ReadDescriptor&) = delete;

  // The size of a regular file, or -1 for anything else (a FIFO, a device).
  long long RegularSize() const {
    struct stat info {};
    if (::fstat(fd_, &info) != 0) throw IoError("cannot stat " + path_.string() + ": " + std::strerror(errno));
    return S_ISREG(info.st_mode) ? static_cast<long long>(info.st_size) : -1;
  }

  // Up to `size` bytes into `buffer`; 0 at the end of the file. Throws on a read error.
  std::size_t Read(char* buffer, std::size_t size) {
    while (true) {
      const ssize_t got = ::read(fd_, buffer, size);
      if (got >= 0) return static_cast<std::size_t>(got);
      if (errno == EINTR) continue;
      throw IoError("read of " + path_.string() + " failed: " + std::strerror(errno));
    }
  }

 private:
  std::filesystem::path path_;
  int fd_ = -1;
};

}  // namespace

void ReadFileInChunks(const std::filesystem::path& path, const std::function<void(std::string_view)>& on_chunk,
                      std::size_t chunk_size) {
  ReadDescriptor file(path);
  std::string buffer(std::max<std::size_t>(chunk_size, 1), '\0');
  while (true) {
    const std::size_t got = file.Read(buffer.data(), buffer.size());
    if (got == 0) return;
    on_chunk(std::string_view(buffer.data(), got));
  }
}

std::string ReadFile(const std::filesystem::path& path) {
  ReadDescriptor file(path);
  const long long expected = file.RegularSize();
  std::string content;
  // Allocate the whole file up front: running out of memory is an error, never a prefix.
  try {
    content.resize(expected > 0 ? static_cast<std::size_t>(expected) : std::size_t{0});
  } catch (const std::bad_alloc&) {
    throw IoError("cannot read " + path.string() + ": not enough memory for its " + std::to_string(expected) +
                  " bytes");
  }
  std::size_t filled = 0;
  while (filled < content.size()) {
    const std::size_t got = file.Read(content.data() + filled, content.size() - filled);
    if (got == 0) break;
    filled += got;
  }
  // A stream of unknown size, or a regular file that grew meanwhile: read on to the end.
  if (filled == content.size()) {
    char piece[64 * 1024];
    while (const std::size_t got = file.Read(piece, sizeof(piece))) {
      try {
        content.append(piece, got);
      } catch (const std::bad_alloc&) {
        throw IoError("cannot read " + path.string() + ": not enough memory after " + std::to_string(filled) +
                      " bytes");
      }
      filled += got;
    }
  }
  if (expected >= 0 && filled < static_cast<std::size_t>(expected)) {
    throw IoError("read of " + path.string() + " ended after " + std::to_string(filled) + " of " +
                  std::to_string(expected) + " bytes");
  }
  content.resize(filled);
  return content;
}

std::string ReadFileAtMost(const std::filesystem::path& path, std::size_t max_bytes, std::string_view what) {
  const auto not_regular = [&] {
    return InputError(path.string(), 0, "", "not a regular file (" + std::string(what) + " must be a regular file)");
  };
  const auto too_large = [&](const std::string& amount) {
    return InputError(path.string(), 0, "",
                      amount + ": " + std::string(what) + " is at most " + std::to_string(max_bytes) + " bytes");
  };
  // Checked before opening: opening a FIFO waits for a writer.
  struct stat info {};
  if (::stat(path.c_str(), &info) == 0 && !S_ISREG(info.st_mode)) throw not_regular();
  ReadDescriptor file(path);
  const long long size = file.RegularSize();
  if (size < 0) throw not_regular();
  if (static_cast<unsigned long long>(size) > max_bytes) throw too_large(std::to_string(size) + " bytes");
  std::string content;
  content.reserve(static_cast<std::size_t>(size));
  // Read to the end, not to the size of fstat: a file that grew meanwhile is bounded too.
  char piece[64 * 1024];
  while (const std::size_t got = file.Read(piece, sizeof(piece))) {
    content.append(piece, got);
    if (content.size() > max_bytes) throw too_large("more than " + std::to_string(max_bytes) + " bytes");
  }
  return content;
}

std::filesystem::path PathInside(const std::filesystem::path& root, const std::filesystem::path& relative) {
  auto fail = [&](const std::string& why) {
    return Error("output path '" + relative.string() + "' under " + root.string() + ": " + why);
  };
  if (relative.empty()) throw fail("empty");
  if (relative.native().find('\0') != std::string::npos) throw fail("holds a NUL character");
  if (relative.has_root_path()) throw fail("is absolute: it must stay inside the output folder");
  const std::filesystem::path normal = relative.lexically_normal();
  for (const auto& part : normal) {
    if (part == "..") throw fail("leaves the output folder");
  }
  if (normal == ".") return root;
  return root / normal;
}

}  // namespace terrafe
