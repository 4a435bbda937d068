#include "terrafe/core/file_io.h"
#include "test_support.h"

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "terrafe/core/error.h"

namespace terrafe {
namespace {

namespace fs = std::filesystem;

class FileIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = terrafe::testing::TempRoot() /
           ("terrafe_file_io_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(FileIoTest, WritesAtomicallyAndCreatesParents) {
  const fs::path target = dir_ / "a" / "b" / "out.txt";
  WriteFileAtomically(target, "hello\n");
  EXPECT_EQ(ReadFile(target), "hello\n");
  WriteFileAtomically(target, "second");
  EXPECT_EQ(ReadFile(target), "second");
  // Only the target remains: no temporary files left behind.
  int entries = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(target.parent_path())) ++entries;
  EXPECT_EQ(entries, 1);
}

TEST_F(FileIoTest, AbandonedWriterLeavesTargetUntouched) {
  const fs::path target = dir_ / "keep.txt";
  WriteFileAtomically(target, "original");
  {
    AtomicFileWriter writer(target);
    writer.stream() << "partial";
    // destroyed without Commit(), as when an exception unwinds
  }
  EXPECT_EQ(ReadFile(target), "original");
  int entries = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(dir_)) ++entries;
  EXPECT_EQ(entries, 1);
}

// Runs `write` in a child process whose files may not grow beyond `limit_bytes`
// (RLIMIT_FSIZE, SIGXFSZ ignored: write(2) fails with EFBIG as on a full disk).
// Returns the IoError message the child caught, or "" when it caught none.
std::string ErrorWhenFilesAreLimited(rlim_t limit_bytes, const std::function<void()>& write) {
  int pipe_fds[2];
  EXPECT_EQ(::pipe(pipe_fds), 0);
  const pid_t child = ::fork();
  if (child == 0) {
    ::close(pipe_fds[0]);
    std::signal(SIGXFSZ, SIG_IGN);
    const rlimit limit{limit_bytes, limit_bytes};
    ::setrlimit(RLIMIT_FSIZE, &limit);
    std::string message;
    try {
      write();
    } catch (const IoError& e) {
      message = e.what();
    }
    [[maybe_unused]] const auto sent = ::write(pipe_fds[1], message.data(), message.size());
    ::_exit(0);
  }
  ::close(pipe_fds[1]);
  std::string message;
  char buffer[512];
  for (ssize_t n; (n = ::read(pipe_fds[0], buffer, sizeof buffer)) > 0;) message.append(buffer, n);
  ::close(pipe_fds[0]);
  int status = 0;
  ::waitpid(child, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "child status " << status;
  return message;
}

std::vector<std::string> FileNames(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir)) names.push_back(entry.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST_F(FileIoTest, FullDiskIsACleanErrorAndKeepsThePreviousFile) {
  const fs::path target = dir_ / "checkpoint.bin";
  WriteFileAtomically(target, "previous");
  const std::string big(1 << 20, 'x');
  const std::string error = ErrorWhenFilesAreLimited(64 * 1024, [&] { WriteFileAtomically(target, big); });
  EXPECT_NE(error.find(target.string()), std::string::npos) << error;
  EXPECT_NE(error.find("File too large"), std::string::npos) << error;  // EFBIG's text
  EXPECT_EQ(ReadFile(target), "previous");
  EXPECT_EQ(FileNames(dir_), std::vector<std::string>{"checkpoint.bin"});  // no temporary left

  const std::string streamed = ErrorWhenFilesAreLimited(64 * 1024, [&] {
    AtomicFileWriter writer(target);
    writer.stream() << big;
    writer.Commit();
  });
  EXPECT_NE(streamed.find("File too large"), std::string::npos) << streamed;
  EXPECT_EQ(ReadFile(target), "previous");
  EXPECT_EQ(FileNames(dir_), std::vector<std::string>{"checkpoint.bin"});

  // Within the limit the same child writes normally.
  EXPECT_EQ(ErrorWhenFilesAreLimited(4 << 20, [&] { WriteFileAtomically(target, big); }), "");
  EXPECT_EQ(ReadFile(target), big);
}

TEST_F(FileIoTest, MissingFileNamesThePath) {
  try {
    ReadFile(dir_ / "nope.csv");
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.csv"), std::string::npos);
  }
}

// A config-sized read refuses devices (which never end) and files above the bound, unread.
TEST_F(FileIoTest, ReadFileAtMostRefusesDevicesAndLargeFiles) {
  const fs::path small = dir_ / "small.yaml";
  WriteFileAtomically(small, "a: 1\n");
  EXPECT_EQ(ReadFileAtMost(small, 5, "a config"), "a: 1\n");
  try {
    (void)ReadFileAtMost(small, 4, "a config");
    FAIL() << "a 5-byte file read with a 4-byte bound";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), small.string());
    EXPECT_NE(std::string(e.what()).find("5 bytes: a config is at most 4 bytes"), std::string::npos) << e.what();
  }
  try {
    (void)ReadFileAtMost("/dev/zero", 1 << 20, "a config");
    FAIL() << "/dev/zero read";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/zero: not a regular file (a config must be a regular file)"), std::string::npos)
        << e.what();
  }
  const fs::path fifo = dir_ / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_THROW((void)ReadFileAtMost(fifo, 1 << 20, "a config"), InputError);  // refused, not waited on
  EXPECT_THROW((void)ReadFileAtMost(dir_ / "missing.yaml", 1 << 20, "a config"), IoError);
}

TEST(PathInside, KeepsPathsInsideTheRootAndRefusesTheRest) {
  const fs::path root = "/data/out";
  EXPECT_EQ(PathInside(root, "forest-gravel"), fs::path("/data/out/forest-gravel"));
  EXPECT_EQ(PathInside(root, "a/b"), fs::path("/data/out/a/b"));
  EXPECT_EQ(PathInside(root, "a/../b"), fs::path("/data/out/b"));
  EXPECT_EQ(PathInside(root, "."), root);
  EXPECT_EQ(PathInside("rel", "x"), fs::path("rel/x"));
  for (const char* bad : {"", "..", "../x", "forest-/../../../escaped", "a/../../b", "/etc/passwd", "a/b/../../.."}) {
    EXPECT_THROW(PathInside(root, bad), Error) << bad;
  }
  EXPECT_THROW(PathInside(root, std::string("a\0b", 3)), Error);
  try {
    PathInside(root, "forest-/../../../escaped");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("leaves the output folder"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("/data/out"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace terrafe
