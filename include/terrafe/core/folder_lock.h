#pragma once
// An exclusive lock on an output folder, so that two runs never write into one folder
// at once (two `reproduce` on one --out, two `train` on one run folder): the second is
// refused, naming the first.
//
// The lock is flock(2) (advisory, exclusive, non-blocking) on <folder>/.terrafe.lock,
// through an open file description of the lock's own: two FolderLock objects exclude
// each other even inside one process, and the kernel drops the lock when its holder
// exits, however it ends (kill -9 included), so a stale file never blocks a later run.
// While held the file names the holder, one "key value" per line:
//   pid 12345
//   host node07
//   command terrafe reproduce --out out/reproduce
// The file is emptied on release but not removed: removing it would let a waiting run
// lock the old file while a third locks a new one.

#include <filesystem>
#include <string>

#include "terrafe/core/error.h"

namespace terrafe {

struct FolderLockHolder {
  long pid = 0;  // 0: not known (the holder had not written its name yet)
  std::string host;
  std::string command;  // its command line, arguments separated by spaces
};

// Another run holds the folder's lock. what(): "<folder> is in use by another terrafe
// run (pid 12345 on node07: terrafe reproduce ...); wait for it to finish or use another folder".
class FolderLockedError : public Error {
 public:
  FolderLockedError(const std::filesystem::path& folder, FolderLockHolder holder);
  const FolderLockHolder& holder() const { return holder_; }

 private:
  FolderLockHolder holder_;
};

class FolderLock {
 public:
  static constexpr const char* kFileName = ".terrafe.lock";

  // Creates `folder` (and its parents) if missing and takes its lock without waiting.
  // Throws FolderLockedError when it is held, IoError (with the errno text) when the
  // folder or the lock file cannot be created or the file system refuses locks.
  explicit FolderLock(const std::filesystem::path& folder);
  ~FolderLock();  // empties the lock file and releases the lock
  FolderLock(FolderLock&& other) noexcept;
  FolderLock& operator=(FolderLock&& other) noexcept;
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

  const std::filesystem::path& folder() const { return folder_; }

 private:
  void Release() noexcept;

  std::filesystem::path folder_;
  int fd_ = -1;
  bool held_ = false;
};

}  // namespace terrafe
