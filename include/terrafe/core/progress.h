#pragma once
// A progress bar with rate and ETA for long work, written to stderr.
// On a terminal it redraws one line; otherwise (CI, pipes, a job's log file) it prints a
// line at every 10 % so logs stay short. Silent when TERRAFE_NO_PROGRESS is set.
// Resumed work (a training from its checkpoint) starts at `initial`: the rate and the ETA
// count only what this run did, not the units done before it.

#include <chrono>
#include <cstdint>
#include <string>

namespace terrafe {

class ProgressBar {
 public:
  ProgressBar(std::string label, std::int64_t total, std::int64_t initial = 0);
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  // Sets the number of finished units (clamped to total) and redraws if due.
  void Update(std::int64_t done);
  void Advance(std::int64_t delta = 1) { Update(done_ + delta); }
  // Draws the final state and ends the line. Called by the destructor if needed.
  void Finish();

 private:
  void Draw(bool force);

  std::string label_;
  std::int64_t total_;
  std::int64_t initial_;
  std::int64_t done_;
  bool enabled_;
  bool interactive_;
  bool finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

// "1h02m", "3m05s", "12.3s".
std::string FormatDuration(double seconds);

// One progress line without its "\r" or "\n": label, bar, percent, done/total, elapsed,
// ETA = (total − done) / rate with rate = (done − initial) / elapsed_s, and
// "(resumed at <initial>)" when initial > 0. ETA "?" before this run has done a unit.
std::string FormatProgress(const std::string& label, std::int64_t done, std::int64_t total, std::int64_t initial,
                           double elapsed_s);

}  // namespace terrafe
