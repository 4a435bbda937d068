#include "terrafe/core/file_io.h"

#include <atomic>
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

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError("cannot open " + path.string() + " for reading");
  std::ostringstream content;
  content << in.rdbuf();
  if (in.bad()) throw IoError("read of " + path.string() + " failed");
  return content.str();
}

}  // namespace terrafe
