#pragma once
// A progress bar with rate and ETA for long work, written to stderr.
// On a terminal it redraws one line; otherwise (CI, pipes) it prints a line at
// every 10 % so logs stay short. Silent when TERRAFE_NO_PROGRESS is set.

#include <chrono>
#include <cstdint>
#include <string>

namespace terrafe {

class ProgressBar {
 public:
  ProgressBar(std::string label, std::int64_t total);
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
  std::int64_t done_ = 0;
  bool enabled_;
  bool interactive_;
  bool finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

// "1h02m", "3m05s", "12.3s".
std::string FormatDuration(double seconds);

}  // namespace terrafe
