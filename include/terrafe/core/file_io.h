#pragma once
// Atomic file output: content goes to a temporary file beside the target, which is
// renamed over the target only once it is complete, so an interrupted run never
// leaves a half-written file.

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <string_view>

namespace terrafe {

// Writes `content` to `path` atomically: a temporary file beside it, written with
// checked write(2)s, fsync'd, then renamed over `path` (and the directory synced).
// Creates missing parent directories. On failure (ENOSPC, EFBIG, EIO, ...) throws
// IoError naming `path` and the errno text, removes the temporary file and leaves
// any previous `path` untouched.
void WriteFileAtomically(const std::filesystem::path& path, std::string_view content);

// Collects the content in memory; Commit() writes it with WriteFileAtomically. If the
// writer is destroyed without Commit() (an exception, an early return), nothing is
// written and the target is untouched.
class AtomicFileWriter {
 public:
  explicit AtomicFileWriter(std::filesystem::path path);
  ~AtomicFileWriter();
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  std::ostream& stream() { return out_; }
  void Commit();

 private:
  std::filesystem::path path_;
  std::ostringstream out_;
  bool committed_ = false;
};

// Reads a whole file (a regular file, or a FIFO/device read to its end). Throws IoError
// naming the path and the errno text when it cannot be opened or a read fails, or when
// memory for it cannot be allocated: never returns a prefix of the file.
std::string ReadFile(const std::filesystem::path& path);

// Reads a small input file (a config): a regular file of at most max_bytes. Anything else
// (a device such as /dev/zero, a FIFO, a larger file) is refused unread with an InputError
// "<path>: not a regular file (<what> must be a regular file)" / "<path>: N bytes: <what> is at most M
// bytes"; IoError as ReadFile when it cannot be opened or read.
std::string ReadFileAtMost(const std::filesystem::path& path, std::size_t max_bytes, std::string_view what);

// Reads a file front to back in pieces of at most chunk_size bytes, calling on_chunk for
// each (the view is valid during the call only), so that a large file is never held in
// memory whole. Throws IoError like ReadFile; exceptions of on_chunk propagate.
void ReadFileInChunks(const std::filesystem::path& path, const std::function<void(std::string_view)>& on_chunk,
                      std::size_t chunk_size = std::size_t{1} << 20);

// `relative` joined under `root`, checked to stay inside it: what a run writes under its
// output folder from names that come from input (terrain names, labels). Throws Error
// when `relative` is empty, absolute, holds a NUL, or leaves `root` once read lexically
// ("a/../b" is "b", "a/../../b" leaves). Symbolic links are not followed: the check is on
// the path as it will be written. Returns root / relative, normalised.
std::filesystem::path PathInside(const std::filesystem::path& root, const std::filesystem::path& relative);

}  // namespace terrafe
