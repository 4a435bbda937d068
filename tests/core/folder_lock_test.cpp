#include "terrafe/core/folder_lock.h"

#include <csignal>
#include <filesystem>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "terrafe/core/file_io.h"

namespace terrafe {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("terrafe_folder_lock_" + name);
  fs::remove_all(dir);
  return dir;
}

// A child process that takes the lock, reports through a pipe, then waits for a byte
// on a second pipe (or to be killed).
struct LockingChild {
  explicit LockingChild(const fs::path& folder) {
    int ready[2], go[2];
    EXPECT_EQ(::pipe(ready), 0);
    EXPECT_EQ(::pipe(go), 0);
    pid = ::fork();
    if (pid == 0) {
      ::close(ready[0]);
      ::close(go[1]);
      char status = 'y';
      try {
        FolderLock lock(folder);
        [[maybe_unused]] auto w = ::write(ready[1], &status, 1);
        char byte;
        [[maybe_unused]] auto r = ::read(go[0], &byte, 1);
      } catch (...) {
        status = 'n';
        [[maybe_unused]] auto w = ::write(ready[1], &status, 1);
      }
      ::_exit(0);
    }
    ::close(ready[1]);
    ::close(go[0]);
    release_fd = go[1];
    char status = 0;
    EXPECT_EQ(::read(ready[0], &status, 1), 1);
    EXPECT_EQ(status, 'y');
    ::close(ready[0]);
  }
  void Exit() {
    const char byte = 'x';
    [[maybe_unused]] auto w = ::write(release_fd, &byte, 1);
    Wait();
  }
  void Kill() {
    ::kill(pid, SIGKILL);
    Wait();
  }
  void Wait() {
    ::close(release_fd);
    int status = 0;
    ::waitpid(pid, &status, 0);
  }
  pid_t pid = -1;
  int release_fd = -1;
};

TEST(FolderLock, ASecondProcessIsRefusedNamingTheHoldersPidAndCommand) {
  const fs::path dir = FreshDir("two_processes");
  LockingChild child(dir);
  try {
    FolderLock second(dir);
    FAIL() << "two processes hold " << dir;
  } catch (const FolderLockedError& e) {
    EXPECT_EQ(e.holder().pid, child.pid);
    const std::string message = e.what();
    EXPECT_NE(message.find(dir.string() + " is in use by another terrafe run (pid " + std::to_string(child.pid)),
              std::string::npos)
        << message;
    // The command line is the test binary's (the child is a fork of it).
    EXPECT_NE(e.holder().command.find("test_core"), std::string::npos) << e.holder().command;
    EXPECT_FALSE(e.holder().host.empty());
  }
  child.Exit();
  // Released with the holder's exit: the folder is free again, and the file names us.
  FolderLock mine(dir);
  const std::string content = ReadFile(dir / FolderLock::kFileName);
  EXPECT_EQ(content.rfind("pid " + std::to_string(::getpid()) + "\nhost ", 0), 0u) << content;
  EXPECT_NE(content.find("\ncommand "), std::string::npos) << content;
}

TEST(FolderLock, AKilledHolderLeavesNoStaleLock) {
  const fs::path dir = FreshDir("killed");
  LockingChild child(dir);
  const pid_t dead = child.pid;
  child.Kill();  // kill -9: no destructor ran, the file still names it
  EXPECT_NE(ReadFile(dir / FolderLock::kFileName).find("pid " + std::to_string(dead)), std::string::npos);
  EXPECT_NO_THROW(FolderLock lock(dir));
}

TEST(FolderLock, TwoLockObjectsInOneProcessExcludeEachOther) {
  const fs::path dir = FreshDir("one_process");
  {
    FolderLock first(dir);
    EXPECT_TRUE(fs::is_directory(dir));  // created
    EXPECT_THROW(FolderLock second(dir), FolderLockedError);
    // The refused opener did not erase the holder's name.
    EXPECT_NE(ReadFile(dir / FolderLock::kFileName).find("pid " + std::to_string(::getpid())), std::string::npos);
    FolderLock moved = std::move(first);  // still held through the moved-to object
    EXPECT_THROW(FolderLock third(dir), FolderLockedError);
  }
  // Released and emptied; the file stays.
  EXPECT_TRUE(fs::exists(dir / FolderLock::kFileName));
  EXPECT_EQ(ReadFile(dir / FolderLock::kFileName), "");
  EXPECT_NO_THROW(FolderLock again(dir));
}

TEST(FolderLock, AFolderThatCannotBeCreatedIsAnIoErrorWithTheReason) {
  const fs::path dir = FreshDir("not_a_dir");
  fs::create_directories(dir);
  WriteFileAtomically(dir / "file", "x");
  try {
    FolderLock lock(dir / "file" / "sub");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot create directory " + (dir / "file" / "sub").string()),
              std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("Not a directory"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace terrafe
