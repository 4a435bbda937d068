#pragma once
// The executor options shared by `reproduce` and `sweep` (experiments/job_graph.h).
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "commands.h"
#include "terrafe/experiments/job_graph.h"

namespace terrafe::cli {

struct ExecutorArgs {
  std::string executor = "local";
  int jobs = 1;
  std::string slurm_config;
  std::string partition, account, qos;
  std::vector<std::string> sbatch_options;
  int max_retries = -1;
  double poll_s = 0.0;
  bool dry_run = false;
  bool print_graph = false;
  bool list_jobs = false;
  // one job (what the executors run)
  std::string job;
  int job_threads = 0;
};

inline void AddExecutorOptions(CLI::App* cmd, ExecutorArgs& a) {
  cmd->add_option("--executor", a.executor,
                  "How the jobs run (see --print-graph): local = --jobs processes on this machine; slurm = sbatch job "
                  "arrays with afterok dependencies, resubmission, adoption after a driver restart (docs/slurm.md)")
      ->check(CLI::IsMember({"local", "slurm"}))
      ->capture_default_str();
  cmd->add_option("--jobs,-j", a.jobs,
                  "local: jobs at once; each gets cores/jobs threads (or --threads, whichever is smaller)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--slurm-config", a.slurm_config,
                  "slurm: resources per job kind (cpus, mem, time), partition/account/qos/extra sbatch options, "
                  "YAML (example: configs/slurm.yaml); default: built-in resources")
      ->check(CLI::ExistingFile);
  cmd->add_option("--partition", a.partition, "slurm: sbatch --partition (overrides the config file)");
  cmd->add_option("--account", a.account, "slurm: sbatch --account (overrides the config file)");
  cmd->add_option("--qos", a.qos, "slurm: sbatch --qos (overrides the config file)");
  cmd->add_option("--sbatch-option", a.sbatch_options,
                  "slurm: one more sbatch option for every job, a long option with its value, e.g. "
                  "--sbatch-option=--constraint=avx512 (repeatable; no spaces, quotes or control characters)");
  cmd->add_option("--max-retries", a.max_retries, "slurm: resubmissions of a failed job (default 2)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--poll", a.poll_s, "slurm: seconds between two squeue polls (default 5)")->check(CLI::PositiveNumber);
  cmd->add_flag("--dry-run", a.dry_run, "slurm: print the sbatch scripts it would submit and exit");
  cmd->add_flag("--print-graph", a.print_graph,
                "Print the job graph (jobs per kind, each job and what it needs, done or not) and exit");
  cmd->add_flag("--list-jobs", a.list_jobs,
                "Print one line per job for scripts, tab-separated: id, kind, done or todo, the folder it writes "
                "under --out (- when none; a file belongs to the deepest folder above it), and exit");
  cmd->add_option("--job", a.job, "Run one job of the graph in --out (what the executors invoke)")->group("");
  cmd->add_option("--job-threads", a.job_threads, "Threads of that job")->group("");
}

// Options validated and the Slurm configuration read; `threads`: --threads (0: not given).
inline experiments::ExecutorOptions MakeExecutorOptions(const ExecutorArgs& a, int threads, bool quiet) {
  experiments::ExecutorOptions executor;
  executor.executor = a.executor;
  executor.jobs = a.jobs;
  executor.threads = threads;
  executor.dry_run = a.dry_run;
  executor.show_progress = !quiet;
  if (a.dry_run && a.executor != "slurm") ThrowUsageError("--dry-run prints sbatch scripts: it needs --executor slurm");
  if (a.executor == "slurm") {
    executor.slurm = experiments::LoadSlurmOptions(a.slurm_config);
    // The flags' values go into the sbatch scripts too: checked like the file's.
    auto checked = [](const std::string& flag, const std::string& key, const std::string& value) {
      const std::string problem = experiments::SbatchValueProblem(key, value);
      if (!problem.empty()) ThrowUsageError(flag + ": " + problem);
      return value;
    };
    if (!a.partition.empty()) executor.slurm.partition = checked("--partition", "partition", a.partition);
    if (!a.account.empty()) executor.slurm.account = checked("--account", "account", a.account);
    if (!a.qos.empty()) executor.slurm.qos = checked("--qos", "qos", a.qos);
    for (const auto& o : a.sbatch_options) executor.slurm.extra.push_back(checked("--sbatch-option", "extra", o));
    if (a.max_retries >= 0) executor.slurm.max_retries = a.max_retries;
    if (a.poll_s > 0) executor.slurm.poll_s = a.poll_s;
  }
  return executor;
}

inline void PrintJobGraph(const experiments::JobGraph& graph, std::ostream& out) {
  out << "jobs per kind:";
  for (const auto& [kind, count] : graph.CountByKind()) out << " " << kind << " " << count;
  out << " (" << graph.jobs.size() << " in all)\n";
  for (const auto& job : graph.jobs) {
    out << "  " << job.id << " [" << job.kind << "]" << (job.done ? " done" : "");
    if (!job.needs.empty()) {
      out << " <-";
      for (const auto& n : job.needs) out << " " << n;
    }
    out << "\n";
  }
}

// One line per job: id, kind, "done" or "todo", folder ("-" when none), tab-separated.
inline void PrintJobList(const experiments::JobGraph& graph, std::ostream& out) {
  for (const auto& job : graph.jobs) {
    out << job.id << '\t' << job.kind << '\t' << (job.done ? "done" : "todo") << '\t'
        << (job.folder.empty() ? std::string("-") : job.folder.generic_string()) << '\n';
  }
}

inline std::filesystem::path ThisBinary() { return std::filesystem::read_symlink("/proc/self/exe"); }

}  // namespace terrafe::cli
