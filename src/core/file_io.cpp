#include "terrafe/core/file_io.h"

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

}  // namespace

AtomicFileWriter::AtomicFileWriter(std::filesystem::path path)
    : path_(std::move(path)), temp_path_(TempPathFor(path_)) {
  EnsureParent(path_);
  out_.open(temp_path_, std::ios::binary | std::ios::trunc);
  if (!out_) throw IoError("cannot open " + temp_path_.string() + " for writing");
}

AtomicFileWriter::~AtomicFileWriter() {
  if (committed_) return;
  out_.close();
  std::error_code ec;
  std::filesystem::remove(temp_path_, ec);
}

void AtomicFileWriter::Commit() {
  out_.flush();
  const bool write_ok = static_cast<bool>(out_);
  out_.close();
  if (!write_ok) throw IoError("write to " + temp_path_.string() + " failed");
  std::error_code ec;
  std::filesystem::rename(temp_path_, path_, ec);
  if (ec) throw IoError("cannot rename " + temp_path_.string() + " to " + path_.string() + ": " + ec.message());
  committed_ = true;
}

void WriteFileAtomically(const std::filesystem::path& path, std::string_view content) {
  AtomicFileWriter writer(path);
  writer.stream().write(content.data(), static_cast<std::streamsize>(content.size()));
  writer.Commit();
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

}  // namespace terrafe
