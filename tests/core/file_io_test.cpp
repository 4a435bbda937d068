#include "terrafe/core/file_io.h"
#include "test_support.h"

#include <gtest/gtest.h>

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

TEST_F(FileIoTest, MissingFileNamesThePath) {
  try {
    ReadFile(dir_ / "nope.csv");
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("nope.csv"), std::string::npos);
  }
}

}  // namespace
}  // namespace terrafe
