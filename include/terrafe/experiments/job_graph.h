#pragma once
// A graph of jobs, each one `terrafe` invocation, and the executors that run it:
//   local  --jobs N processes on this machine (posix_spawn, no shell), never more threads than
//          cores in total: each job gets max(1, cores / N) threads (or fewer when asked)
//   slurm  one sbatch job array per job kind and dependency set, --dependency=afterok on the
//          jobs it needs, resources per kind from configs/slurm.yaml; the driver polls squeue /
//          sacct (scontrol where accounting is off), resubmits a failed job up to N times with
//          the reason, and a rerun adopts jobs still queued or running (<out>/jobs/slurm.json)
// A job's result is its stage record (<out>/stages/<id>.json, experiments/reproduce.h): the
// driver decides "done" from the record alone, so which executor ran a job never changes what
// it wrote, and a rerun skips finished jobs whichever executor ran them.
//
// Locks: the driver holds the output folder's lock (<out>/.terrafe.lock) for the whole run;
// a job never takes it (its driver holds it, possibly on another node) but takes the lock of
// its own folder <out>/jobs/<id>/, so one job never runs twice at once (an adopted Slurm job
// and a hand-started one). Jobs write only their own outputs and their own record.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace terrafe::experiments {

struct GraphJob {
  std::string id;    // unique, file-name safe: "train-fe-seed0"
  std::string kind;  // resources and job arrays are per kind: "collect", "train", "navigate", ...
  std::vector<std::string> needs;  // ids of the jobs that must finish first
  bool done = false;               // finished before with the same configuration (its record)
  std::vector<std::string> argv;   // the one terrafe invocation that runs it (argv[0] = terrafe)
  std::filesystem::path log;       // its stdout and stderr
  // Where it writes its outputs, relative to the output folder ("eval", "navigate/FE/trials00-04");
  // empty: no folder of its own. Folders nest (the navigate gather's holds the blocks'): a file
  // belongs to the job with the deepest folder above it.
  std::filesystem::path folder;
};

struct JobGraph {
  std::vector<GraphJob> jobs;  // in a valid order (every job after those it needs)
  // Jobs per kind, e.g. {"collect": 8, "train": 20, ...}.
  std::map<std::string, int> CountByKind() const;
  // Throws terrafe::Error for an unknown or circular need, or a duplicate id.
  void Check() const;
};

// Resources of one job kind on Slurm.
struct SlurmResources {
  int cpus = 1;
  std::string mem = "2G";      // sbatch --mem
  std::string time = "01:00:00";  // sbatch --time
};

struct SlurmOptions {
  std::map<std::string, SlurmResources> kinds;  // kinds not listed get `fallback`
  SlurmResources fallback;
  std::string partition, account, qos;
  std::vector<std::string> extra;  // more sbatch options, as they are ("--constraint=avx512")
  int max_retries = 2;             // resubmissions of a failed job
  double poll_s = 5.0;             // between two squeue polls
  double shared_fs_grace_s = 60.0; // how long a finished job's record may take to appear here
  std::string sbatch = "sbatch", squeue = "squeue", sacct = "sacct", scontrol = "scontrol", scancel = "scancel";
  const SlurmResources& For(const std::string& kind) const;
};

// Defaults for the reproduce job kinds, then the YAML file's `defaults:`, `kinds:` and
// top-level keys (partition, account, qos, extra, max_retries, poll_s). Unknown keys,
// wrong types, a key given twice, a second document, YAML tags and any value that
// SbatchValueProblem refuses are InputError naming file, line and key (core/yaml.h).
// Empty path: the defaults.
SlurmOptions LoadSlurmOptions(const std::filesystem::path& yaml_file);

// Why `value` cannot be the value of sbatch option `key` in a script's "#SBATCH" line,
// or "" when it can. Every value becomes part of a bash script, so each has a charset and
// none holds whitespace, quotes or control characters:
//   partition, account, qos  Slurm names: letters, digits, _ . + -, several joined by commas
//   mem                      digits, then K, M, G or T ("8G")
//   time                     [days-]hours[:minutes[:seconds]], minutes, UNLIMITED, INFINITE
//   extra                    one long option "--name" or "--name=value", value of letters,
//                            digits and _ . , : = + / @ % & | * [ ] -; not one that terrafe
//                            sets itself (--array, --job-name, --output, --error,
//                            --dependency, --wrap, --parsable, --kill-on-invalid-dep)
//   job-name (anything else) a Slurm name
// At most 256 characters.
std::string SbatchValueProblem(const std::string& key, const std::string& value);

struct ExecutorOptions {
  std::string executor = "local";  // "local" | "slurm"
  int jobs = 1;                    // local: processes at once
  int threads = 0;                 // per job (0: cores / jobs for local, the kind's cpus for slurm)
  bool dry_run = false;            // slurm: print the scripts instead of submitting
  bool show_progress = true;
  SlurmOptions slurm;
};

struct ExecutorReport {
  int ran = 0, skipped = 0, adopted = 0, resubmitted = 0, submitted = 0;
};

// Runs every job not done; returns when all finished. Throws terrafe::Error naming the first
// failed job, its exit status (or Slurm state and reason) and its log. `out` holds jobs/.
ExecutorReport RunJobGraph(const JobGraph& graph, const std::filesystem::path& out, const ExecutorOptions& options);

// The sbatch script of one submission (one kind; several ids form a job array), as submitted.
// Every #SBATCH value is checked with SbatchValueProblem (OptionsError), the job ids are
// shell-quoted.
std::string SlurmScript(const std::string& kind, const std::vector<const GraphJob*>& jobs,
                        const std::filesystem::path& out, const SlurmOptions& options, int threads,
                        const std::string& job_name = "");

// What a job's process does around its work (`reproduce --job`, `sweep --job`): with
// TERRAFE_DIE_WITH=<pid> (the local executor) it dies with that driver; takes the lock of
// <out>/jobs/<id>/ (never <out>'s, which its driver holds); writes <out>/jobs/<id>/token (host,
// pid, Slurm job: the driver's shared-file-system check) and appends that line to .../starts;
// runs `run`; then writes .../finished (`hash`), which the Slurm driver reads.
void RunAsGraphJob(const std::filesystem::path& out, const std::string& id, const std::string& hash,
                   const std::function<void()>& run);

// Threads per job so that jobs × threads <= cores (at least 1).
int ThreadsPerJob(int jobs, int requested);

}  // namespace terrafe::experiments
