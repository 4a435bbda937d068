#include "terrafe/experiments/job_graph.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>
#include <random>
#include <regex>
#include <thread>
#include <type_traits>

#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/yaml.h"
#include "terrafe/experiments/subprocess.h"

extern char** environ;

namespace terrafe::experiments {
namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// ---------------------------------------------------------------- graph

std::map<std::string, int> JobGraph::CountByKind() const {
  std::map<std::string, int> counts;
  for (const auto& job : jobs) ++counts[job.kind];
  return counts;
}

void JobGraph::Check() const {
  std::set<std::string> seen;
  for (const auto& job : jobs) {
    for (const auto& need : job.needs) {
      if (!seen.count(need)) throw Error("job graph: '" + job.id + "' needs '" + need + "', which is not before it");
    }
    if (!seen.insert(job.id).second) throw Error("job graph: two jobs named '" + job.id + "'");
  }
}

int ThreadsPerJob(int jobs, int requested) {
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  const int fair = std::max(1, cores / std::max(1, jobs));
  return requested > 0 ? std::min(requested, fair) : fair;
}

namespace {

std::string Elapsed(Clock::time_point start) {
  return FormatDuration(std::chrono::duration<double>(Clock::now() - start).count());
}

// The last `lines` lines of a log, for a failure message.
std::string Tail(const fs::path& log, int lines) {
  std::string text;
  try {
    text = ReadFile(log);
  } catch (const std::exception&) {
    return "";
  }
  // Start after the `lines`-th newline from the end (a trailing newline not counted).
  std::size_t end = text.size();
  if (end > 0 && text[end - 1] == '\n') --end;
  std::size_t start = end;
  for (int i = 0; i < lines && start > 0; ++i) {
    const std::size_t nl = text.rfind('\n', start - 1);
    start = nl == std::string::npos ? 0 : nl;
    if (nl == std::string::npos) break;
  }
  return text.substr(start < text.size() && text[start] == '\n' ? start + 1 : start);
}

// ---------------------------------------------------------------- local executor

pid_t Spawn(const std::vector<std::string>& argv, const fs::path& log) {
  fs::create_directories(log.parent_path());
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  // The job dies with its driver (RunReproduceJob sets PR_SET_PDEATHSIG), so a killed
  // driver leaves no job running behind it that a rerun would collide with.
  std::vector<std::string> env_strings;
  for (char** e = environ; *e; ++e) {
    if (std::strncmp(*e, "TERRAFE_DIE_WITH=", 17) != 0) env_strings.emplace_back(*e);
  }
  env_strings.push_back("TERRAFE_DIE_WITH=" + std::to_string(::getpid()));
  std::vector<char*> env;
  for (auto& e : env_strings) env.push_back(e.data());
  env.push_back(nullptr);
  pid_t pid = 0;
  const int error = ::posix_spawn(&pid, args[0], &actions, nullptr, args.data(), env.data());
  posix_spawn_file_actions_destroy(&actions);
  if (error != 0) throw Error("cannot run " + argv[0] + ": " + std::strerror(error));
  return pid;
}

// Ctrl-C (SIGINT) or SIGTERM while the local executor runs. Without this the driver died at
// once and its jobs with it (PR_SET_PDEATHSIG: SIGKILL), so a training lost the steps since
// its last checkpoint; or, where SIGINT is ignored (a background job of a script), the driver
// went on starting the next job after each interrupted one.
volatile std::sig_atomic_t g_stop_signal = 0;
volatile std::sig_atomic_t g_stop_count = 0;
extern "C" void OnStopSignal(int signal) {
  g_stop_signal = signal;
  g_stop_count = g_stop_count + 1;
}

// Catches SIGINT and SIGTERM for its lifetime and restores the previous handlers.
class StopSignals {
 public:
  StopSignals() {
    g_stop_signal = 0;
    g_stop_count = 0;
    struct sigaction action {};
    action.sa_handler = OnStopSignal;
    sigemptyset(&action.sa_mask);
    ::sigaction(SIGINT, &action, &previous_int_);
    ::sigaction(SIGTERM, &action, &previous_term_);
  }
  ~StopSignals() {
    ::sigaction(SIGINT, &previous_int_, nullptr);
    ::sigaction(SIGTERM, &previous_term_, nullptr);
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

 private:
  struct sigaction previous_int_ {};
  struct sigaction previous_term_ {};
};

ExecutorReport RunLocal(const JobGraph& graph, const ExecutorOptions& options) {
  // On the first signal no job starts any more and each running one gets SIGINT (a training
  // saves its checkpoint and exits); the driver waits for them, then reports the interruption.
  // A second signal kills what still runs.
  const StopSignals stop_signals;
  int forwarded = 0;
  ExecutorReport report;
  const int threads = ThreadsPerJob(options.jobs, options.threads);
  std::set<std::string> done;
  std::vector<const GraphJob*> waiting;
  for (const auto& job : graph.jobs) {
    if (job.done) {
      done.insert(job.id);
      ++report.skipped;
    } else {
      waiting.push_back(&job);
    }
  }
  const int total = static_cast<int>(waiting.size());
  if (options.show_progress && report.skipped > 0) {
    std::cerr << "jobs: " << report.skipped << " done before with the same configuration, " << total << " to run\n";
  }
  struct Running {
    const GraphJob* job;
    Clock::time_point start;
  };
  std::map<pid_t, Running> running;
  std::string failure;                 // the first failed job's message
  std::set<std::string> failed;        // failed jobs and the dependents cancelled with them
  std::vector<std::string> cancelled;  // dependents never started because a need failed
  std::vector<std::string> interrupted;  // jobs a signal stopped
  int finished = 0;
  while (!waiting.empty() || !running.empty()) {
    if (g_stop_count > forwarded) {
      const int signal = forwarded == 0 ? SIGINT : SIGKILL;
      forwarded = g_stop_count;
      if (options.show_progress) {
        std::cerr << (signal == SIGINT ? "interrupted: no new job starts; waiting for the running ones to save and "
                                         "stop (again to kill them)\n"
                                       : "interrupted again: killing the running jobs\n");
      }
      for (const auto& [pid, r] : running) ::kill(pid, signal);
    }
    if (g_stop_count > 0) {
      if (running.empty()) break;
      waiting.clear();
    }
    // A job that needs a failed one never starts; everything else goes on (a sweep keeps
    // its independent runs), and the run reports the failure at the end. `waiting` keeps the
    // graph's order (every job after those it needs), so one pass cancels the dependents of
    // the dependents too.
    for (auto it = waiting.begin(); it != waiting.end();) {
      const auto& needs = (*it)->needs;
      if (std::any_of(needs.begin(), needs.end(), [&](const auto& n) { return failed.count(n) > 0; })) {
        failed.insert((*it)->id);
        cancelled.push_back((*it)->id);
        ++finished;
        if (options.show_progress) {
          std::cerr << "[" << finished << "/" << total << "] cancel " << (*it)->id << " (a job it needs failed)\n";
        }
        it = waiting.erase(it);
      } else {
        ++it;
      }
    }
    // Start what is ready, up to --jobs at once.
    for (auto it = waiting.begin(); it != waiting.end() && static_cast<int>(running.size()) < options.jobs;) {
      const GraphJob* job = *it;
      const bool ready = std::all_of(job->needs.begin(), job->needs.end(), [&](const auto& n) { return done.count(n) > 0; });
      if (!ready) {
        ++it;
        continue;
      }
      auto argv = job->argv;
      argv.push_back("--job-threads");
      argv.push_back(std::to_string(threads));
      const pid_t pid = Spawn(argv, job->log);
      running[pid] = {job, Clock::now()};
      if (options.show_progress) {
        std::cerr << fmt::format("[{}/{}] start  {} ({} thread{}; log {})\n", finished + running.size(), total, job->id,
                                 threads, threads == 1 ? "" : "s", job->log.string());
      }
      it = waiting.erase(it);
    }
    if (running.empty()) {
      if (!waiting.empty()) throw Error("job graph: '" + waiting.front()->id + "' can never start (a need is missing)");
      break;
    }
    // Polled, so that a signal handled on any thread of the driver is seen within 50 ms.
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid < 0) {
      if (errno == EINTR) continue;
      throw Error(std::string("waitpid: ") + std::strerror(errno));
    }
    if (pid == 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    const auto found = running.find(pid);
    if (found == running.end()) continue;  // not one of ours
    const Running r = found->second;
    running.erase(found);
    ++finished;
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (code == 0) {
      done.insert(r.job->id);
      ++report.ran;
      if (options.show_progress) {
        std::cerr << fmt::format("[{}/{}] done   {} ({})\n", finished, total, r.job->id, Elapsed(r.start));
      }
    } else if (g_stop_count > 0) {
      if (options.show_progress) std::cerr << "[" << finished << "/" << total << "] stopped " << r.job->id << "\n";
      interrupted.push_back(r.job->id);
    } else {
      failed.insert(r.job->id);
      if (options.show_progress) std::cerr << "[" << finished << "/" << total << "] FAILED " << r.job->id << "\n";
      if (!failure.empty()) {
        failure += fmt::format("\njob '{}' failed too ({}); its log: {}", r.job->id,
                               WIFEXITED(status) ? "exit status " + std::to_string(code)
                                                 : "killed by signal " + std::to_string(WTERMSIG(status)),
                               r.job->log.string());
        continue;
      }
      failure = fmt::format("job '{}' failed ({}); its log: {}\n{}", r.job->id,
                            WIFEXITED(status) ? "exit status " + std::to_string(code)
                                              : "killed by signal " + std::to_string(WTERMSIG(status)),
                            r.job->log.string(), Tail(r.job->log, 8));
    }
  }
  if (g_stop_count > 0) {
    throw Error(fmt::format("interrupted by {} after {} of {} jobs{}{}; the finished jobs are kept and interrupted "
                            "trainings saved a checkpoint: rerun the same command to resume",
                            g_stop_signal == SIGTERM ? "SIGTERM" : "SIGINT", report.ran, total,
                            interrupted.empty() ? "" : fmt::format(" (stopped: {})", fmt::join(interrupted, ", ")),
                            failure.empty() ? "" : "; before it, " + failure));
  }
  if (!failure.empty()) {
    if (!cancelled.empty()) {
      failure += fmt::format("\nnot started because a job they need failed: {}", fmt::join(cancelled, ", "));
    }
    throw Error(failure + "\n(the jobs that finished are kept: rerun to resume)");
  }
  return report;
}

// ---------------------------------------------------------------- slurm executor


std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty()) lines.push_back(line);
  }
  return lines;
}

std::vector<std::string> Split(const std::string& text, char sep) {
  std::vector<std::string> parts;
  std::string part;
  std::istringstream in(text);
  while (std::getline(in, part, sep)) parts.push_back(part);
  return parts;
}

// What the driver knows of one job's current Slurm submission.
struct Submission {
  std::string slurm_id;  // "1234_0" (array job 1234, task 0)
  int attempt = 0;       // 1 for the first submission
  // Written before sbatch runs: the submission's unique job name and this job's array task,
  // so a driver killed between sbatch and recording its id leaves a successor what it needs
  // to find the job in the queue (squeue -n) instead of submitting it twice.
  std::string pending_name;
  int task = 0;
};

fs::path StatePath(const fs::path& out) { return out / "jobs" / "slurm.json"; }

std::map<std::string, Submission> ReadState(const fs::path& out) {
  std::map<std::string, Submission> state;
  const fs::path path = StatePath(out);
  if (!fs::exists(path)) return state;
  json j;
  try {
    j = json::parse(ReadFile(path));
    for (const auto& [id, s] : j.at("jobs").items()) {
      state[id] = {s.at("slurm_id").get<std::string>(), s.at("attempt").get<int>(), s.value("pending_name", std::string()),
                   s.value("task", 0)};
    }
  } catch (const json::exception& e) {
    throw InputError(path.string(), 0, "jobs", std::string("not a Slurm submission record (") + e.what() + ")");
  }
  return state;
}

void WriteState(const fs::path& out, const std::map<std::string, Submission>& state) {
  json jobs = json::object();
  for (const auto& [id, s] : state) {
    jobs[id] = {{"slurm_id", s.slurm_id}, {"attempt", s.attempt}};
    if (!s.pending_name.empty()) {
      jobs[id]["pending_name"] = s.pending_name;
      jobs[id]["task"] = s.task;
    }
  }
  WriteFileAtomically(StatePath(out), json{{"jobs", jobs}}.dump(2) + "\n");
}

// State of a job no longer (or never) seen by squeue: sacct, else scontrol (kept MinJobAge).
struct FinalState {
  std::string state;   // COMPLETED, FAILED, TIMEOUT, CANCELLED, OUT_OF_MEMORY, NODE_FAIL, ... or "" (unknown)
  std::string reason;  // exit code, Slurm's reason
};

FinalState QueryFinal(const SlurmOptions& options, const std::string& slurm_id) {
  FinalState final_state;
  const auto sacct = RunProcess({options.sacct, "-n", "-P", "-X", "-j", slurm_id, "-o", "JobID,State,ExitCode,Reason"});
  if (sacct.started && sacct.exit_code == 0) {
    for (const auto& line : SplitLines(sacct.output)) {
      const auto f = Split(line, '|');
      if (f.size() >= 3 && f[0] == slurm_id) {
        final_state.state = Split(f[1], ' ').front();
        final_state.reason = "exit code " + f[2] + (f.size() > 3 && f[3] != "None" ? ", " + f[3] : "");
      }
    }
    if (!final_state.state.empty()) return final_state;
  }
  const auto show = RunProcess({options.scontrol, "-o", "show", "job", slurm_id});
  if (show.started && show.exit_code == 0) {
    std::string fields = show.output;
    std::replace(fields.begin(), fields.end(), '\n', ' ');
    for (const auto& field : Split(fields, ' ')) {
      if (field.rfind("JobState=", 0) == 0) final_state.state = field.substr(9);
      if (field.rfind("ExitCode=", 0) == 0) final_state.reason = "exit code " + field.substr(9) + final_state.reason;
      if (field.rfind("Reason=", 0) == 0 && field != "Reason=None") final_state.reason += ", " + field.substr(7);
    }
  }
  return final_state;
}

// Jobs squeue still holds: slurm id -> "STATE reason".
std::map<std::string, std::string> QueryQueue(const SlurmOptions& options, const std::set<std::string>& array_ids) {
  std::map<std::string, std::string> queued;
  if (array_ids.empty()) return queued;
  std::string list;
  for (const auto& id : array_ids) list += (list.empty() ? "" : ",") + id;
  const auto result = RunProcess({options.squeue, "-h", "-r", "-j", list, "-o", "%i|%T|%r"});
  if (!result.started) throw Error(options.squeue + ": " + result.start_error + " (is Slurm installed here?)");
  // squeue fails with "Invalid job id" once every listed job left the queue: nothing queued.
  for (const auto& line : SplitLines(result.output)) {
    const auto f = Split(line, '|');
    if (f.size() >= 2 && f[0].find('_') != std::string::npos) queued[f[0]] = f[1] + (f.size() > 2 ? " " + f[2] : "");
  }
  return queued;
}

std::string ArrayId(const std::string& slurm_id) { return slurm_id.substr(0, slurm_id.find('_')); }

}  // namespace

const SlurmResources& SlurmOptions::For(const std::string& kind) const {
  const auto it = kinds.find(kind);
  return it == kinds.end() ? fallback : it->second;
}

std::string SbatchValueProblem(const std::string& key, const std::string& value) {
  // Each value becomes one "#SBATCH --<key>=<value>" line of a bash script: whatever it
  // holds beyond these characters (a newline above all, which would start a shell command)
  // is refused rather than escaped.
  static const std::regex kName(R"([A-Za-z0-9_.+-]+(,[A-Za-z0-9_.+-]+)*)");
  static const std::regex kMem(R"([0-9]+[KMGT]?)");
  static const std::regex kTime(R"(([0-9]+-)?[0-9]+(:[0-9]+){0,2}|UNLIMITED|INFINITE)");
  static const std::regex kOption(R"(--([a-z][a-z0-9-]*)(=[A-Za-z0-9_.,:=+/@%&|*\[\]-]+)?)");
  // Options the driver sets itself (and relies on): an override would break it.
  static const std::set<std::string> kReserved = {"array",      "job-name", "output",   "error",
                                                  "dependency", "wrap",     "parsable", "kill-on-invalid-dep"};
  constexpr std::size_t kMaxLength = 256;
  if (value.size() > kMaxLength) return "longer than " + std::to_string(kMaxLength) + " characters";
  if (key == "mem") {
    if (!std::regex_match(value, kMem)) return "'" + value + "' is not a size like 8G (digits, then K, M, G or T)";
  } else if (key == "time") {
    if (!std::regex_match(value, kTime)) {
      return "'" + value + "' is not a Slurm time limit ([days-]hours:minutes:seconds, minutes, ...)";
    }
  } else if (key == "extra") {
    std::smatch match;
    if (!std::regex_match(value, match, kOption)) {
      return "must be one long sbatch option, --name or --name=value, of letters, digits and _ . , : = + / @ % & | * [ "
             "] - "
             "(no spaces, quotes or control characters)";
    }
    if (kReserved.count(match[1].str())) return "--" + match[1].str() + " is set by terrafe itself";
  } else if (!std::regex_match(value, kName)) {
    return "must be a Slurm name (letters, digits and _ . + -; several separated by commas), without spaces, quotes "
           "or control characters";
  }
  return "";
}

std::string SlurmScript(const std::string& kind, const std::vector<const GraphJob*>& jobs, const fs::path& out,
                        const SlurmOptions& options, int threads, const std::string& job_name) {
  const SlurmResources& r = options.For(kind);
  const std::string name = job_name.empty() ? "terrafe-" + kind : job_name;
  // Checked again here: the options may not come from LoadSlurmOptions.
  for (const auto& [key, value] : std::vector<std::pair<std::string, std::string>>{{"job-name", name},
                                                                                   {"mem", r.mem},
                                                                                   {"time", r.time},
                                                                                   {"partition", options.partition},
                                                                                   {"account", options.account},
                                                                                   {"qos", options.qos}}) {
    if (value.empty() && key != "mem" && key != "time") continue;
    const std::string problem = SbatchValueProblem(key, value);
    if (!problem.empty()) throw OptionsError("Slurm " + key + ": " + problem);
  }
  for (const auto& e : options.extra) {
    const std::string problem = SbatchValueProblem("extra", e);
    if (!problem.empty()) throw OptionsError("Slurm extra option: " + problem);
  }
  // sbatch reads the #SBATCH lines itself, up to the first blank: the path can hold
  // neither whitespace nor a control character (a newline would end the line).
  const std::string output = (fs::absolute(out) / "jobs" / "slurm-%A_%a.out").string();
  for (const char c : output) {
    if (static_cast<unsigned char>(c) <= ' ' || c == 0x7f || c == '"' || c == '\'') {
      throw OptionsError("Slurm: the output folder's path " + ShellQuote(output) +
                         " holds a space, quote or control character, which an #SBATCH line cannot carry");
    }
  }
  std::ostringstream s;
  s << "#!/bin/bash\n"
    << "# terrafe: " << jobs.size() << " " << kind << " job(s), one per array task\n"
    << "#SBATCH --job-name=" << name << "\n"
    << "#SBATCH --array=0-" << jobs.size() - 1 << "\n"
    << "#SBATCH --cpus-per-task=" << r.cpus << "\n"
    << "#SBATCH --mem=" << r.mem << "\n"
    << "#SBATCH --time=" << r.time << "\n"
    << "#SBATCH --output=" << output << "\n"
    << "#SBATCH --kill-on-invalid-dep=yes\n";
  if (!options.partition.empty()) s << "#SBATCH --partition=" << options.partition << "\n";
  if (!options.account.empty()) s << "#SBATCH --account=" << options.account << "\n";
  if (!options.qos.empty()) s << "#SBATCH --qos=" << options.qos << "\n";
  for (const auto& e : options.extra) s << "#SBATCH " << e << "\n";
  s << "set -euo pipefail\n"
    << "ids=(";
  for (const auto* job : jobs) s << " " << ShellQuote(job->id);
  s << " )\nid=${ids[$SLURM_ARRAY_TASK_ID]}\n"
    << "case \"$id\" in\n";
  for (const auto* job : jobs) {
    s << "  " << ShellQuote(job->id) << ") log=" << ShellQuote(fs::absolute(job->log).string()) << "; cmd=(";
    for (const auto& a : job->argv) s << " " << ShellQuote(a);
    s << " ) ;;\n";
  }
  s << "esac\n"
    << "mkdir -p \"$(dirname \"$log\")\"\n"
    << "exec \"${cmd[@]}\" --job-threads " << (threads > 0 ? std::to_string(threads) : "\"${SLURM_CPUS_PER_TASK:-1}\"")
    << " >\"$log\" 2>&1\n";
  return s.str();
}

namespace {

ExecutorReport RunSlurm(const JobGraph& graph, const fs::path& out, const ExecutorOptions& options) {
  ExecutorReport report;
  const SlurmOptions& slurm = options.slurm;
  std::map<std::string, const GraphJob*> by_id;
  std::set<std::string> done;
  for (const auto& job : graph.jobs) {
    by_id[job.id] = &job;
    if (job.done) done.insert(job.id);
  }
  report.skipped = static_cast<int>(done.size());
  auto state = options.dry_run ? std::map<std::string, Submission>{} : ReadState(out);
  std::set<std::string> alive;  // submitted, queued or running
  // Adopt what a previous driver submitted and Slurm still holds.
  {
    // Submissions a killed driver had started but not recorded: found by their unique name.
    for (auto& [id, s] : state) {
      if (s.pending_name.empty() || !s.slurm_id.empty() || done.count(id) || !by_id.count(id)) continue;
      const auto found = RunProcess({slurm.squeue, "-h", "-r", "-n", s.pending_name, "-o", "%i"});
      for (const auto& line : SplitLines(found.output)) {
        if (line.size() > 1 && line.substr(line.find('_') + 1) == std::to_string(s.task)) {
          s.slurm_id = line;
          ++s.attempt;
        }
      }
      s.pending_name.clear();
    }
    std::set<std::string> arrays;
    for (const auto& [id, s] : state) {
      if (!done.count(id) && by_id.count(id)) arrays.insert(ArrayId(s.slurm_id));
    }
    const auto queued = QueryQueue(slurm, arrays);
    for (const auto& [id, s] : state) {
      if (done.count(id) || !by_id.count(id)) continue;
      if (queued.count(s.slurm_id)) {
        alive.insert(id);
        ++report.adopted;
        std::cerr << "adopted " << id << " (Slurm job " << s.slurm_id << ", " << queued.at(s.slurm_id) << ")\n";
      }
    }
  }
  const auto start = Clock::now();
  int announced_done = -1, submissions = 0;
  std::map<std::string, Clock::time_point> missing_since;  // left the queue, record not seen yet
  while (done.size() < graph.jobs.size()) {
    // Submit, one array per kind, every job whose needs are done or on their way.
    std::map<std::string, std::vector<const GraphJob*>> batches;
    for (const auto& job : graph.jobs) {
      if (done.count(job.id) || alive.count(job.id)) continue;
      const bool ready = std::all_of(job.needs.begin(), job.needs.end(),
                                     [&](const auto& n) { return done.count(n) || alive.count(n); });
      if (ready) batches[job.kind].push_back(&job);
    }
    // Kinds in graph order, so a dry run prints them in the order they would be submitted.
    std::vector<std::string> kinds;
    for (const auto& job : graph.jobs) {
      if (batches.count(job.kind) && std::find(kinds.begin(), kinds.end(), job.kind) == kinds.end()) kinds.push_back(job.kind);
    }
    for (const auto& kind : kinds) {
      const auto& jobs = batches[kind];
      std::set<std::string> after;
      for (const auto* job : jobs) {
        for (const auto& need : job->needs) {
          if (alive.count(need)) after.insert(state[need].slurm_id);
        }
      }
      const std::string name = fmt::format("terrafe-{}-{:08x}", kind, static_cast<std::uint32_t>(std::random_device{}()));
      const std::string script = SlurmScript(kind, jobs, out, slurm, options.threads, name);
      std::vector<std::string> argv = {slurm.sbatch, "--parsable"};
      std::string dependency;
      if (!after.empty()) {
        for (const auto& a : after) dependency += (dependency.empty() ? "afterok:" : ":") + a;
        argv.push_back("--dependency=" + dependency);
      }
      const fs::path script_path = out / "jobs" / "sbatch" / fmt::format("{:02d}-{}.sbatch", ++submissions, kind);
      if (options.dry_run) {
        std::cout << "# sbatch --parsable" << (dependency.empty() ? "" : " --dependency=" + dependency) << " "
                  << script_path.string() << "\n"
                  << script << "\n";
        for (const auto* job : jobs) {
          state[job->id].slurm_id = "$" + kind + std::to_string(submissions);  // the id sbatch would print
          alive.insert(job->id);
        }
        continue;
      }
      WriteFileAtomically(script_path, script);
      for (std::size_t i = 0; i < jobs.size(); ++i) {
        auto& s = state[jobs[i]->id];
        s.slurm_id.clear();
        s.pending_name = name;
        s.task = static_cast<int>(i);
      }
      WriteState(out, state);
      // A marker left by an earlier configuration must not pass for this submission's.
      for (const auto* job : jobs) fs::remove(out / "jobs" / job->id / "finished");
      argv.push_back(script_path.string());
      const auto result = RunProcess(argv);
      if (!result.started || result.exit_code != 0) {
        throw Error("sbatch of the " + kind + " jobs failed" +
                    (result.started ? " (exit " + std::to_string(result.exit_code) + "): " + result.output
                                    : ": " + result.start_error) +
                    "script: " + script_path.string());
      }
      const std::string array = Split(SplitLines(result.output).back(), ';').front();
      for (std::size_t i = 0; i < jobs.size(); ++i) {
        auto& s = state[jobs[i]->id];
        s.slurm_id = array + "_" + std::to_string(i);
        s.pending_name.clear();
        ++s.attempt;
        alive.insert(jobs[i]->id);
      }
      WriteState(out, state);  // before anything else: a killed driver's successor adopts these
      report.submitted += static_cast<int>(jobs.size());
      if (options.show_progress) {
        std::cerr << "submitted " << jobs.size() << " " << kind << " job(s) as Slurm array " << array
                  << (dependency.empty() ? "" : " (" + dependency + ")") << "\n";
      }
    }
    if (options.dry_run) {
      if (batches.empty()) break;
      continue;
    }
    // Poll.
    std::set<std::string> arrays;
    for (const auto& id : alive) arrays.insert(ArrayId(state[id].slurm_id));
    const auto queued = QueryQueue(slurm, arrays);
    int running = 0, pending = 0;
    for (auto it = alive.begin(); it != alive.end();) {
      const std::string id = *it;
      const auto& s = state[id];
      const GraphJob& job = *by_id[id];
      if (queued.count(s.slurm_id)) {
        (queued.at(s.slurm_id).rfind("RUNNING", 0) == 0 ? running : pending) += 1;
        missing_since.erase(id);
        ++it;
        continue;
      }
      // Gone from the queue: its marker says whether it finished.
      if (job.done || fs::exists(out / "jobs" / id / "finished")) {
        done.insert(id);
        missing_since.erase(id);
        it = alive.erase(it);
        continue;
      }
      const FinalState final_state = QueryFinal(slurm, s.slurm_id);
      if (final_state.state == "COMPLETED" || final_state.state.empty()) {
        // Finished for Slurm but not visible here (yet): a shared file system may lag a little.
        auto [since, inserted] = missing_since.emplace(id, Clock::now());
        const double waited = std::chrono::duration<double>(Clock::now() - since->second).count();
        if (waited < slurm.shared_fs_grace_s) {
          ++it;
          continue;
        }
        const bool token = fs::exists(out / "jobs" / id / "token");
        throw Error(fmt::format(
            "Slurm job {} ({}) left the queue ({}) but {} not visible here after {:.0f} s: the output folder {} must be "
            "on a file system every node shares (and the job must see the same path); its log: {}",
            s.slurm_id, id, final_state.state.empty() ? "state unknown" : final_state.state,
            token ? "its record is" : "neither its token nor its record is", waited, fs::absolute(out).string(),
            job.log.string()));
      }
      it = alive.erase(it);
      missing_since.erase(id);
      const bool needs_done =
          std::all_of(job.needs.begin(), job.needs.end(), [&](const auto& n) { return done.count(n) > 0; });
      if (!needs_done) continue;  // cancelled because a need failed: resubmitted with it
      if (s.attempt > slurm.max_retries) {
        throw Error(fmt::format("job '{}' failed on Slurm {} time(s), last as {} ({}, {}); its log: {}\n{}", id,
                                s.attempt, s.slurm_id, final_state.state, final_state.reason, job.log.string(),
                                Tail(job.log, 8)));
      }
      ++report.resubmitted;
      std::cerr << "resubmitting " << id << ": Slurm job " << s.slurm_id << " ended " << final_state.state << " ("
                << final_state.reason << "), attempt " << s.attempt << " of " << slurm.max_retries + 1 << "; log "
                << job.log.string() << "\n";
    }
    if (options.show_progress && static_cast<int>(done.size()) != announced_done) {
      announced_done = static_cast<int>(done.size());
      std::cerr << fmt::format("slurm: {}/{} done, {} running, {} pending ({})\n", done.size(), graph.jobs.size(),
                               running, pending, Elapsed(start));
    }
    if (done.size() < graph.jobs.size()) {
      std::this_thread::sleep_for(std::chrono::duration<double>(slurm.poll_s));
    }
  }
  report.ran = static_cast<int>(graph.jobs.size()) - report.skipped;
  return report;
}

}  // namespace

ExecutorReport RunJobGraph(const JobGraph& graph, const fs::path& out, const ExecutorOptions& options) {
  graph.Check();
  if (options.executor == "local") {
    if (options.jobs < 1) throw OptionsError("jobs: must be >= 1");
    return RunLocal(graph, options);
  }
  if (options.executor == "slurm") return RunSlurm(graph, out, options);
  throw OptionsError("executor: '" + options.executor + "' is not local or slurm");
}

void RunAsGraphJob(const fs::path& out, const std::string& id, const std::string& hash,
                   const std::function<void()>& run) {
  // Started by a local driver: die with it (a rerun then finds no job of ours still running).
  if (const char* parent = std::getenv("TERRAFE_DIE_WITH")) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (std::to_string(::getppid()) != parent) throw Error("job " + id + ": its driver (pid " + parent + ") is gone");
  }
  const fs::path job_dir = out / "jobs" / id;
  // One process per job at a time (the driver holds <out>'s own lock).
  const FolderLock lock(job_dir);
  fs::remove(job_dir / "finished");
  char host[256] = {};
  ::gethostname(host, sizeof host - 1);
  const char* slurm_job = std::getenv("SLURM_JOB_ID");
  // The token: the driver checks it sees what the job writes (a shared file system).
  WriteFileAtomically(job_dir / "token", fmt::format("host {}\npid {}\nslurm_job {}\n", host, ::getpid(),
                                                     slurm_job ? slurm_job : "-"));
  // Every start of the job, one line: a job started twice shows here.
  std::ofstream(job_dir / "starts", std::ios::app)
      << fmt::format("host {} pid {} slurm_job {}\n", host, ::getpid(), slurm_job ? slurm_job : "-");
  run();
  WriteFileAtomically(job_dir / "finished", hash + "\n");
}

// ---------------------------------------------------------------- configs/slurm.yaml

namespace {

std::string Where(const fs::path& file, const YAML::Node& node) {
  return fmt::format("{}:{}", file.string(), node.Mark().line + 1);
}

template <typename T>
T Scalar(const fs::path& file, const YAML::Node& node, const std::string& key) {
  if (!node.IsScalar()) throw InputError(file.string(), node.Mark().line + 1, key, "wrong type (must be one value)");
  if constexpr (!std::is_same_v<T, std::string>) {
    if (IsQuotedYamlScalar(node)) {
      throw InputError(file.string(), node.Mark().line + 1, key,
                       "wrong type ('" + node.Scalar() + "' is quoted: a string)");
    }
  }
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(file.string(), node.Mark().line + 1, key, "wrong type");
  }
}

// A value that reaches the sbatch script: checked by SbatchValueProblem.
std::string SbatchValue(const fs::path& file, const YAML::Node& node, const std::string& key,
                        const std::string& sbatch_key) {
  const std::string value = Scalar<std::string>(file, node, key);
  const std::string problem = SbatchValueProblem(sbatch_key, value);
  if (!problem.empty()) throw InputError(file.string(), node.Mark().line + 1, key, problem);
  return value;
}

void ReadResources(const fs::path& file, const YAML::Node& node, const std::string& path, SlurmResources* r) {
  if (!node.IsMap()) throw InputError(file.string(), node.Mark().line + 1, path, "must be a map (cpus, mem, time)");
  for (const auto& kv : node) {
    const std::string key = kv.first.as<std::string>();
    const std::string field = path + "." + key;
    if (key == "cpus") {
      r->cpus = Scalar<int>(file, kv.second, field);
      if (r->cpus < 1) throw InputError(file.string(), kv.second.Mark().line + 1, field, "must be >= 1");
    } else if (key == "mem") {
      r->mem = SbatchValue(file, kv.second, field, "mem");
    } else if (key == "time") {
      r->time = SbatchValue(file, kv.second, field, "time");
    } else {
      throw InputError(file.string(), kv.first.Mark().line + 1, field, "unknown key (known: cpus, mem, time)");
    }
  }
}

}  // namespace

SlurmOptions LoadSlurmOptions(const fs::path& file) {
  SlurmOptions o;
  // Defaults sized for the paper preset on a typical node (see docs/slurm.md).
  o.fallback = {1, "2G", "00:30:00"};
  o.kinds["collect"] = {1, "2G", "00:30:00"};
  o.kinds["train"] = {4, "8G", "12:00:00"};
  o.kinds["eval"] = {4, "8G", "02:00:00"};
  o.kinds["adapt"] = {2, "4G", "01:00:00"};
  o.kinds["kstep"] = {4, "8G", "02:00:00"};
  o.kinds["timelapse"] = {1, "2G", "00:30:00"};
  o.kinds["compare"] = {2, "4G", "02:00:00"};
  o.kinds["navigate"] = {8, "8G", "06:00:00"};
  if (file.empty()) return o;
  const YAML::Node root = LoadYamlFileStrictly(file);
  if (root.IsNull()) return o;
  if (!root.IsMap()) throw InputError(file.string(), 1, "", "must be a map of keys");
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    const YAML::Node& v = kv.second;
    if (key == "partition" || key == "account" || key == "qos") {
      (key == "partition" ? o.partition : key == "account" ? o.account : o.qos) = SbatchValue(file, v, key, key);
    } else if (key == "extra") {
      if (!v.IsSequence()) throw InputError(file.string(), v.Mark().line + 1, key, "must be a list of sbatch options");
      for (const auto& e : v) o.extra.push_back(SbatchValue(file, e, key, "extra"));
    } else if (key == "max_retries") {
      o.max_retries = Scalar<int>(file, v, key);
      if (o.max_retries < 0) throw InputError(file.string(), v.Mark().line + 1, key, "must be >= 0");
    } else if (key == "poll_s") {
      o.poll_s = Scalar<double>(file, v, key);
      if (!(o.poll_s > 0)) throw InputError(file.string(), v.Mark().line + 1, key, "must be > 0");
    } else if (key == "defaults") {
      ReadResources(file, v, key, &o.fallback);
      for (auto& [kind, r] : o.kinds) ReadResources(file, v, key, &r);
    } else if (key == "kinds") {
      if (!v.IsMap()) throw InputError(file.string(), v.Mark().line + 1, key, "must be a map kind -> resources");
      for (const auto& k : v) {
        const std::string kind = k.first.as<std::string>();
        static const std::regex kKind(R"([A-Za-z0-9_-]{1,64})");
        if (!std::regex_match(kind, kKind)) {
          throw InputError(file.string(), k.first.Mark().line + 1, key + "." + kind,
                           "a job kind is a name of 1 to 64 letters, digits, _ and -");
        }
        SlurmResources r = o.For(kind);
        ReadResources(file, k.second, key + "." + kind, &r);
        o.kinds[kind] = r;
      }
    } else {
      throw InputError(file.string(), kv.first.Mark().line + 1, key,
                       "unknown key (known: partition, account, qos, extra, max_retries, poll_s, defaults, kinds)");
    }
  }
  return o;
}

}  // namespace terrafe::experiments
