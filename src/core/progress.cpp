#include "terrafe/core/progress.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <unistd.h>

namespace terrafe {

std::string FormatDuration(double seconds) {
  char buffer[32];
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  if (seconds < 60.0) {
    std::snprintf(buffer, sizeof buffer, "%.1fs", seconds);
  } else if (seconds < 3600.0) {
    const int s = static_cast<int>(seconds);
    std::snprintf(buffer, sizeof buffer, "%dm%02ds", s / 60, s % 60);
  } else {
    const int m = static_cast<int>(seconds / 60.0);
    std::snprintf(buffer, sizeof buffer, "%dh%02dm", m / 60, m % 60);
  }
  return buffer;
}

std::string FormatProgress(const std::string& label, std::int64_t done, std::int64_t total, std::int64_t initial,
                           double elapsed_s) {
  total = std::max<std::int64_t>(total, 1);
  done = std::clamp<std::int64_t>(done, 0, total);
  const double fraction = static_cast<double>(done) / static_cast<double>(total);
  const std::int64_t this_run = done - std::clamp<std::int64_t>(initial, 0, done);
  const double rate = elapsed_s > 0 ? static_cast<double>(this_run) / elapsed_s : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total - done) / rate : NAN;
  constexpr int kWidth = 28;
  std::string bar(static_cast<std::size_t>(fraction * kWidth), '#');
  bar.resize(kWidth, '.');
  char buffer[160];
  std::snprintf(buffer, sizeof buffer, " [%s] %3.0f%% %lld/%lld  %s elapsed, ETA %s", bar.c_str(), 100.0 * fraction,
                static_cast<long long>(done), static_cast<long long>(total), FormatDuration(elapsed_s).c_str(),
                done == total ? "0s" : FormatDuration(eta).c_str());
  std::string line = label + buffer;
  if (initial > 0) line += " (resumed at " + std::to_string(initial) + ")";
  return line;
}

ProgressBar::ProgressBar(std::string label, std::int64_t total, std::int64_t initial)
    : label_(std::move(label)),
      total_(std::max<std::int64_t>(total, 1)),
      initial_(std::clamp<std::int64_t>(initial, 0, total_)),
      done_(initial_),
      enabled_(std::getenv("TERRAFE_NO_PROGRESS") == nullptr),
      interactive_(::isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

ProgressBar::~ProgressBar() {
  if (!finished_) Finish();
}

void ProgressBar::Update(std::int64_t done) {
  done_ = std::clamp<std::int64_t>(done, 0, total_);
  Draw(false);
}

void ProgressBar::Finish() {
  if (finished_) return;
  Draw(true);
  if (enabled_ && interactive_) std::fputc('\n', stderr);
  finished_ = true;
}

void ProgressBar::Draw(bool force) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  const double fraction = static_cast<double>(done_) / static_cast<double>(total_);
  const int decile = static_cast<int>(fraction * 10.0);
  if (interactive_) {
    if (!force && now - last_draw_ < std::chrono::milliseconds(100)) return;
  } else {
    if (!force && decile == last_decile_) return;
    if (force && decile == last_decile_ && done_ != total_) return;
  }
  last_draw_ = now;
  last_decile_ = decile;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const std::string line = FormatProgress(label_, done_, total_, initial_, elapsed);
  std::fprintf(stderr, "%s%s%s", interactive_ ? "\r" : "", line.c_str(), interactive_ ? "   " : "\n");
  std::fflush(stderr);
}

}  // namespace terrafe
