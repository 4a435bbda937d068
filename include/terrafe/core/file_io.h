#pragma once
// Atomic file output: content goes to a temporary file beside the target, which is
// renamed over the target only once it is complete, so an interrupted run never
// leaves a half-written file.

#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <string_view>

namespace terrafe {

// Writes `content` to `path` atomically (temp file + fsync-free rename).
// Creates missing parent directories. Throws IoError on failure.
void WriteFileAtomically(const std::filesystem::path& path, std::string_view content);

// Streams into a temporary file; Commit() renames it onto the target. If the
// writer is destroyed without Commit() (an exception, an early return), the
// temporary file is removed and the target is untouched.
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
  std::filesystem::path temp_path_;
  std::ofstream out_;
  bool committed_ = false;
};

// Reads a whole file (a regular file, or a FIFO/device read to its end). Throws IoError
// naming the path and the errno text when it cannot be opened or a read fails, or when
// memory for it cannot be allocated: never returns a prefix of the file.
std::string ReadFile(const std::filesystem::path& path);

// Reads a file front to back in pieces of at most chunk_size bytes, calling on_chunk for
// each (the view is valid during the call only), so that a large file is never held in
// memory whole. Throws IoError like ReadFile; exceptions of on_chunk propagate.
void ReadFileInChunks(const std::filesystem::path& path, const std::function<void(std::string_view)>& on_chunk,
                      std::size_t chunk_size = std::size_t{1} << 20);

}  // namespace terrafe
