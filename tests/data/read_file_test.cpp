// ReadFile never returns a prefix (issue 12, B.12), and logs are streamed in chunks.
#include "terrafe/core/file_io.h"

#include <gtest/gtest.h>

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "synthetic_log.h"
#include "terrafe/core/error.h"
#include "terrafe/data/log_io.h"

namespace terrafe {
namespace {

namespace fs = std::filesystem;

class ReadFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("terrafe_read_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

std::string Pattern(std::size_t n) {
  std::string s(n, '\0');
  for (std::size_t i = 0; i < n; ++i) s[i] = static_cast<char>('a' + (i * 7919) % 26);
  return s;
}

TEST_F(ReadFileTest, ReadsEveryByteOfARegularFile) {
  for (std::size_t n : {std::size_t{0}, std::size_t{1}, std::size_t{65536}, std::size_t{3 << 20} + 17}) {
    const std::string content = Pattern(n);
    WriteFileAtomically(dir_ / "f", content);
    EXPECT_EQ(ReadFile(dir_ / "f"), content) << n << " bytes";
  }
}

// The failure mode of the issue: the stream failed after opening and a prefix (here:
// nothing) came back as if it were the file. A directory opens but every read fails.
TEST_F(ReadFileTest, AFailingReadIsAnErrorWithTheErrnoText) {
  try {
    ReadFile(dir_);
    FAIL() << "no error for a read that fails";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(dir_.string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("Is a directory"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadFileInChunks(dir_, [](std::string_view) {}), IoError);
  try {
    ReadFile(dir_ / "missing");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos) << e.what();
  }
}

TEST_F(ReadFileTest, AFifoIsReadToItsEnd) {
  const fs::path fifo = dir_ / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const std::string content = Pattern(1 << 20);
  std::thread writer([&] {
    std::ofstream out(fifo, std::ios::binary);
    out.write(content.data(), static_cast<std::streamsize>(content.size()));
  });
  const std::string read = ReadFile(fifo);
  writer.join();
  EXPECT_EQ(read, content);
}

TEST_F(ReadFileTest, ChunksConcatenateToTheFile) {
  const std::string content = Pattern(100003);
  WriteFileAtomically(dir_ / "f", content);
  std::string joined;
  std::size_t chunks = 0;
  ReadFileInChunks(
      dir_ / "f",
      [&](std::string_view chunk) {
        EXPECT_LE(chunk.size(), 4096u);
        joined.append(chunk);
        ++chunks;
      },
      4096);
  EXPECT_EQ(joined, content);
  EXPECT_GE(chunks, 25u);
}

// The streamed reader sees lines cut by chunk boundaries; it must give exactly what the
// in-memory parser gives, with the same line numbers in errors.
TEST_F(ReadFileTest, StreamedLogEqualsTheInMemoryParse) {
  const DrivingLog log = data::testing::MakeSyntheticLog({.duration_s = 120.0});  // ~1.8 MB of odometry
  data::WriteDrivingLog(dir_ / "run", log);
  const DrivingLog streamed = data::ReadDrivingLog(dir_ / "run");
  const auto in_memory = data::ParseOdomCsv(ReadFile(dir_ / "run" / "odom.csv"), "odom.csv");
  ASSERT_EQ(streamed.odom.size(), in_memory.size());
  for (std::size_t i = 0; i < in_memory.size(); ++i) {
    ASSERT_EQ(streamed.odom[i].x, in_memory[i].x);
    ASSERT_EQ(streamed.odom[i].stamp, in_memory[i].stamp);
  }
  // A bad value deep in the file is reported at its line.
  std::string text = ReadFile(dir_ / "run" / "odom.csv");
  std::size_t pos = 0;
  for (int line = 1; line < 9000; ++line) pos = text.find('\n', pos) + 1;
  text.replace(pos, text.find(',', pos) - pos, "abc");
  WriteFileAtomically(dir_ / "run" / "odom.csv", text);
  try {
    data::ReadDrivingLog(dir_ / "run");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 9000u) << e.what();
    EXPECT_EQ(e.field(), "Time");
  }
}

TEST_F(ReadFileTest, AnUnreadableLogFileIsAnIoErrorNotAnEmptyFile) {
  data::WriteDrivingLog(dir_ / "run", data::testing::MakeSyntheticLog({.duration_s = 2.0}));
  fs::remove(dir_ / "run" / "odom.csv");
  fs::create_directory(dir_ / "run" / "odom.csv");
  EXPECT_THROW(data::ReadDrivingLog(dir_ / "run"), IoError);
}

}  // namespace
}  // namespace terrafe
