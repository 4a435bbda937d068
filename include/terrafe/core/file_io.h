#pragma once
// Atomic file output: content goes to a temporary file beside the target, which is
// renamed over the target only once it is complete, so an interrupted run never
// leaves a half-written file.

#include <filesystem>
#include <fstream>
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

// Reads a whole file. Throws IoError naming the path on failure.
std::string ReadFile(const std::filesystem::path& path);

}  // namespace terrafe
