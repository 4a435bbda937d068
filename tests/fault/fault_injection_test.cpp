// Fault injection (issue 12, E.26): a tiny `terrafe train` and a tiny `terrafe reproduce`
// are killed with SIGKILL at seeded random moments and rerun until one run finishes; the
// results must then be byte-identical to those of a run never interrupted: the weights
// and optimizer files, the manifests, the stage records and the metrics (wall-clock
// times aside). The kill moments are fractions, drawn from a seeded Rng, of the
// uninterrupted run's duration on this machine, so they fall before, inside and after
// checkpoint writes alike.

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/file_io.h"
#include "terrafe/core/rng.h"
#include "test_support.h"

extern char** environ;

namespace terrafe {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct RunOutcome {
  bool killed = false;  // SIGKILL arrived before the process ended
  int exit_code = -1;   // when not killed
  double seconds = 0.0;
};

// Runs `terrafe args...` with stdout and stderr appended to `log`; with kill_after_s >= 0,
// sends SIGKILL that many seconds after `marker` was (re)written by this run (after the
// start when `marker` is empty) unless the process has ended by then. *marker_s receives
// when the marker appeared (seconds after the start).
RunOutcome RunCli(const std::vector<std::string>& args, double kill_after_s, const fs::path& log,
                  const fs::path& marker = {}, double* marker_s = nullptr) {
  std::vector<std::string> argv_strings = {TERRAFE_CLI};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  pid_t pid = 0;
  const int spawn_error = posix_spawn(&pid, argv[0], &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawn_error != 0) throw std::runtime_error("cannot start " + argv_strings[0]);

  const auto start = std::chrono::steady_clock::now();
  const auto started_file_time = fs::file_time_type::clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  double timer_start = marker.empty() ? 0.0 : -1.0;
  RunOutcome outcome;
  int status = 0;
  while (true) {
    const pid_t done = waitpid(pid, &status, WNOHANG);
    if (done == pid) break;
    std::error_code ec;
    if (timer_start < 0 && fs::exists(marker, ec) && fs::last_write_time(marker, ec) >= started_file_time) {
      timer_start = elapsed();
      if (marker_s != nullptr) *marker_s = timer_start;
    }
    if (kill_after_s >= 0 && timer_start >= 0 && elapsed() - timer_start >= kill_after_s) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  outcome.seconds = elapsed();
  outcome.killed = WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL;
  outcome.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return outcome;
}

// Kills the command at `kills` seeded random moments within [0.05, 1.0] of `window_s`
// after `marker` appears (see RunCli), then reruns it to the end; returns the number of
// runs killed mid-way.
int RunWithKills(const std::vector<std::string>& args, double window_s, int kills, std::uint64_t seed,
                 const fs::path& log, const fs::path& marker = {}, const std::function<void()>& on_kill = {}) {
  Rng rng(seed);
  int killed = 0;
  for (int i = 0; i < kills; ++i) {
    const double at = rng.Uniform(0.05, 1.0) * window_s;
    const RunOutcome outcome = RunCli(args, at, log, marker);
    if (outcome.killed && on_kill) on_kill();
    WriteFileAtomically(log.string() + ".kills", (fs::exists(log.string() + ".kills") ? ReadFile(log.string() + ".kills") : "") +
                                                   "kill at " + std::to_string(at) + " s: " +
                                                   (outcome.killed ? "killed" : "had ended") + "\n");
    if (outcome.killed) {
      ++killed;
    } else {
      EXPECT_EQ(outcome.exit_code, 0) << "run " << i << " failed before its kill at " << at << " s; see " << log;
    }
  }
  const RunOutcome last = RunCli(args, -1.0, log);
  EXPECT_EQ(last.exit_code, 0) << "the final rerun failed; see " << log << ":\n" << ReadFile(log);
  return killed;
}

// A JSON file without its wall-clock fields (keys "wall_s", "wall_seconds", "steps_per_second", "steps_per_s").
json WithoutTimes(json value) {
  if (value.is_object()) {
    // optimizer_hash: the optimizer file's bytes follow LibTorch's address order from run to
    // run (its records are compared by ZipEntriesSorted instead). A stage record's content
    // hashes (inputs, outputs, results_sha256) cover files and results that hold wall-clock
    // times; those files and results are compared here without their times.
    for (const char* key : {"wall_s", "wall_seconds", "steps_per_second", "steps_per_s", "optimizer_hash", "inputs",
                            "outputs", "results_sha256"}) {
      value.erase(key);
    }
    for (auto& [key, item] : value.items()) item = WithoutTimes(item);
  } else if (value.is_array()) {
    for (auto& item : value) item = WithoutTimes(item);
  }
  return value;
}

// A CSV file without its timing columns: "wall_s", and the update µs of `compare`.
std::string CsvWithoutWallTime(const std::string& text) {
  std::istringstream in(text);
  std::string line, out;
  std::set<std::size_t> timing_columns;
  for (bool header = true; std::getline(in, line); header = false) {
    std::vector<std::string> fields;
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) fields.push_back(f);
    if (header) {
      for (std::size_t i = 0; i < fields.size(); ++i) {
        if (fields[i] == "wall_s" || fields[i].rfind("update_us", 0) == 0) timing_columns.insert(i);
      }
    }
    for (std::size_t i = 0; i < fields.size(); ++i) {
      if (timing_columns.count(i) > 0) continue;
      out += fields[i] + ",";
    }
    out += "\n";
  }
  return out;
}

// The entries of a zip archive (what torch::save writes) as "crc size" lines, sorted: the
// optimizer file's records come in a different order from one identical run to the next
// (LibTorch orders its state by tensor address), their contents do not.
std::string ZipEntriesSorted(const std::string& bytes) {
  std::vector<std::string> entries;
  const auto u16 = [&](std::size_t at) {
    return static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at])) |
           static_cast<std::uint32_t>(static_cast<unsigned char>(bytes[at + 1])) << 8;
  };
  const auto u32 = [&](std::size_t at) { return u16(at) | u16(at + 2) << 16; };
  std::size_t at = 0;
  while (at + 30 <= bytes.size() && u32(at) == 0x04034b50) {  // local file header
    const std::uint32_t crc = u32(at + 14), size = u32(at + 18), name = u16(at + 26), extra = u16(at + 28);
    const std::string name_text = bytes.substr(at + 30, name);
    // The pickled index names the records by their (run-dependent) order: compare payloads only.
    if (name_text.find("/data/") != std::string::npos) {
      entries.push_back(std::to_string(crc) + " " + std::to_string(size));
    }
    at += 30 + name + extra + size;
  }
  std::sort(entries.begin(), entries.end());
  std::string out;
  for (const auto& e : entries) out += e + "\n";
  return out.empty() ? bytes : out;
}

// Every regular file under `root`, by relative path, compared as: JSON without times,
// CSV without the wall_s column, anything else byte for byte. Folders matching `skip`
// (a substring of the relative path) are left out.
std::map<std::string, std::string> Results(const fs::path& root, const std::vector<std::string>& skip) {
  std::map<std::string, std::string> out;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (!entry.is_regular_file()) continue;
    const std::string rel = fs::relative(entry.path(), root).string();
    bool skipped = false;
    for (const auto& s : skip) skipped = skipped || rel.find(s) != std::string::npos;
    if (skipped) continue;
    // Paths inside the outputs name their own folder: compare them relative to it.
    std::string content = ReadFile(entry.path());
    for (std::size_t at = content.find(root.string()); at != std::string::npos;
         at = content.find(root.string(), at)) {
      content.replace(at, root.string().size(), "<out>");
    }
    if (entry.path().extension() == ".json") {
      out[rel] = WithoutTimes(json::parse(content)).dump(1);
    } else if (entry.path().extension() == ".csv") {
      out[rel] = CsvWithoutWallTime(content);
    } else if (entry.path().filename().string().starts_with("optimizer-")) {
      out[rel] = ZipEntriesSorted(content);
    } else {
      out[rel] = content;
    }
  }
  return out;
}

void ExpectSameResults(const fs::path& reference, const fs::path& resumed, const std::vector<std::string>& skip) {
  const auto a = Results(reference, skip);
  const auto b = Results(resumed, skip);
  for (const auto& [path, content] : a) {
    const auto it = b.find(path);
    if (it == b.end()) {
      ADD_FAILURE() << path << " is missing after the interrupted runs";
      continue;
    }
    EXPECT_TRUE(it->second == content) << path << " differs after the interrupted runs ("
                                       << (reference / path) << " vs " << (resumed / path) << ")";
  }
  for (const auto& [path, content] : b) {
    EXPECT_TRUE(a.count(path)) << path << " is left over after the interrupted runs (" << (resumed / path) << ")";
  }
}

fs::path FreshDir(const std::string& name) {
  const fs::path dir = testing::TempRoot() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(FaultInjection, TrainKilledAtRandomMomentsResumesToTheSameResults) {
  const fs::path root = FreshDir("fault-train");
  const fs::path log = root / "log.txt";
  ASSERT_EQ(RunCli({"collect", "--scene", "scene0", "scene2", "--minutes", "0.3", "--seed", "1", "-q", "--out",
                    (root / "data").string()},
                   -1.0, log)
                .exit_code,
            0)
      << ReadFile(log);
  // A checkpoint every third step: a kill between two makes the rerun redo steps. Enough
  // points that the 40 steps last about a second: a loop of a few tens of milliseconds ends
  // before a test process descheduled on loaded cores gets round to its kill (seen on CI).
  WriteFileAtomically(root / "trainer.json", json{{"model", {{"kind", "fe"}, {"num_bases", 4}, {"hidden", {64, 64}}}},
                                        {"functions_per_batch", 2},
                                        {"example_points", 100},
                                        {"query_points", 400},
                                        {"eval_every", 1},
                                        {"checkpoint_every", 3},
                                        {"eval_examples", 10},
                                        {"eval_max_queries", 50}}
                                       .dump());
  const auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"train", "--model", "fe", "--data", (root / "data").string(), "--train-scenes",
                                    "scene0,scene2", "--config", (root / "trainer.json").string(), "--preset",
                                    "quick", "--steps", "40", "--threads", "1", "-q", "--out", out.string()};
  };
  // The kills fall within the training loop: after train_config.json is written (LibTorch
  // loaded, data read), within the time the uninterrupted run then trained.
  double training_start_s = -1.0;
  const RunOutcome reference =
      RunCli(args(root / "reference"), -1.0, log, root / "reference" / "train_config.json", &training_start_s);
  ASSERT_EQ(reference.exit_code, 0) << ReadFile(log);
  ASSERT_GE(training_start_s, 0.0);
  // The training loop's length: from train_config.json to the last checkpoint's manifest.
  const double training_s = std::chrono::duration<double>(
                                fs::last_write_time(root / "reference" / "checkpoint" / "manifest.json") -
                                fs::last_write_time(root / "reference" / "train_config.json"))
                                .count();
  ASSERT_GT(training_s, 0.0);

  // The step of the checkpoint each kill left behind: the next run resumes from it. The
  // kill times come from the reference run's duration; on a loaded machine they may all
  // miss the training loop, so a few seeded attempts, each in a fresh folder; a round in
  // which every run ended before its kill (runs faster than the reference was) draws the
  // next within half the window.
  std::vector<long> left_at;
  int killed = 0;
  fs::path interrupted;
  const auto part_way = [&] {
    return std::any_of(left_at.begin(), left_at.end(), [](long step) { return step > 0 && step < 40; });
  };
  double window_s = training_s;
  for (int attempt = 0; attempt < 4; ++attempt, window_s *= (killed == 0 ? 0.5 : 1.0)) {
    interrupted = root / ("interrupted-" + std::to_string(attempt));
    const fs::path manifest = interrupted / "checkpoint" / "manifest.json";
    left_at.clear();
    killed = RunWithKills(args(interrupted), window_s, 4, /*seed=*/12 + attempt, log,
                          interrupted / "train_config.json", [&] {
                            left_at.push_back(fs::exists(manifest)
                                                  ? json::parse(ReadFile(manifest)).at("step").get<long>()
                                                  : 0L);
                          });
    if (killed >= 1 && part_way()) break;
  }
  EXPECT_GE(killed, 1) << "no run was killed mid-way; the test proved nothing";
  EXPECT_TRUE(part_way())
      << "no kill fell inside the training loop (no part-way checkpoint to resume from); the test proved nothing";
  ExpectSameResults(root / "reference", interrupted, {});
}

TEST(FaultInjection, ReproduceKilledAtRandomMomentsResumesToTheSameResults) {
  const fs::path root = FreshDir("fault-reproduce");
  const fs::path log = root / "log.txt";
  const auto args = [&](const fs::path& out) {
    return std::vector<std::string>{"reproduce", "--minutes", "1",       "--seeds",   "0", "--steps",
                                    "2",         "--trials",  "0",       "--rollouts", "2", "--threads",
                                    "1",         "-q",        "--out",   out.string()};
  };
  const RunOutcome reference = RunCli(args(root / "reference"), -1.0, log);
  ASSERT_EQ(reference.exit_code, 0) << ReadFile(log);

  // A rerun skips the stages that finished, so it is shorter: draw within 60 % of the
  // reference. On shared cores a run can be much faster than the reference was; when every
  // kill of a round came after its run had ended, start afresh with half the window.
  int killed = 0;
  double window_s = 0.6 * reference.seconds;
  for (int attempt = 0; attempt < 4 && killed == 0; ++attempt, window_s *= 0.5) {
    fs::remove_all(root / "interrupted");
    killed = RunWithKills(args(root / "interrupted"), window_s, 3, /*seed=*/26 + attempt, log);
  }
  EXPECT_GE(killed, 1) << "no run was killed mid-way; the test proved nothing";
  // The figures (PNG via gnuplot) and the report's prose carry no result of their own, nor
  // does the executor's bookkeeping (jobs/: each job's log, token with its pid, start lines);
  // compare.md is compare.csv's numbers as tables plus this machine's update µs.
  ExpectSameResults(root / "reference", root / "interrupted",
                    {".png", "report.md", ".stale-", "jobs/", "compare/compare.md"});
}

}  // namespace
}  // namespace terrafe
