// The job graph and its executors (experiments/job_graph.h): the local executor's order,
// concurrency and failure report, the Slurm configuration file and scripts, and the graph
// of the paper preset. The Slurm executor against a real Slurm: slurm_integration_test.sh.
#include "terrafe/experiments/job_graph.h"

#include <gtest/gtest.h>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <thread>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/experiments/reproduce.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(testing::TempDir()) / ("terrafe_job_graph_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// A job that appends "<id> start" and "<id> end" to `trace` (sleeping in between) and exits `code`.
GraphJob ShellJob(const std::string& id, std::vector<std::string> needs, const fs::path& dir, int code = 0) {
  GraphJob job;
  job.id = id;
  job.kind = "k";
  job.needs = std::move(needs);
  const std::string trace = (dir / "trace").string();
  job.argv = {"/bin/sh", "-c",
              "echo " + id + " start >> " + trace + "; sleep 0.2; echo " + id + " end >> " + trace +
                  "; echo threads $2; exit " + std::to_string(code),
              "sh"};
  job.log = dir / "logs" / (id + ".log");
  return job;
}

std::vector<std::string> Lines(const fs::path& file) {
  std::vector<std::string> lines;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

// The message of the Error that running the graph throws; a test failure (naming `expected`)
// when it runs through.
std::string GraphError(const JobGraph& graph, const fs::path& out, const ExecutorOptions& options,
                       const std::string& expected) {
  try {
    RunJobGraph(graph, out, options);
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << expected << " went unreported";
  return {};
}

TEST(JobGraph, ThreadsPerJobNeverExceedTheCoresInTotal) {
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  for (int jobs : {1, 2, 3, 8, 64}) {
    const int threads = ThreadsPerJob(jobs, 0);
    EXPECT_GE(threads, 1);
    if (jobs <= cores) EXPECT_LE(jobs * threads, cores) << jobs;
  }
  EXPECT_EQ(ThreadsPerJob(1, 0), cores);
  EXPECT_EQ(ThreadsPerJob(1, 1), 1);
  EXPECT_EQ(ThreadsPerJob(1, 1000), cores);  // asking for more than the cores gets the cores
}

TEST(JobGraph, CheckRejectsUnknownNeedsAndDuplicateIds) {
  const fs::path dir = FreshDir("check");
  JobGraph graph;
  graph.jobs = {ShellJob("a", {}, dir), ShellJob("b", {"c"}, dir)};
  EXPECT_THROW(graph.Check(), Error);
  graph.jobs = {ShellJob("a", {}, dir), ShellJob("a", {}, dir)};
  EXPECT_THROW(graph.Check(), Error);
  graph.jobs = {ShellJob("a", {}, dir), ShellJob("b", {"a"}, dir)};
  EXPECT_NO_THROW(graph.Check());
  EXPECT_EQ(graph.CountByKind().at("k"), 2);
}

TEST(LocalExecutor, RunsEveryJobAfterItsNeedsAndSkipsDoneOnes) {
  const fs::path dir = FreshDir("order");
  JobGraph graph;
  graph.jobs = {ShellJob("a", {}, dir), ShellJob("b", {}, dir), ShellJob("c", {"a", "b"}, dir),
                ShellJob("d", {"c"}, dir)};
  graph.jobs[1].done = true;  // finished before: not run
  ExecutorOptions options;
  options.jobs = 2;
  options.threads = 1;
  options.show_progress = false;
  const auto report = RunJobGraph(graph, dir, options);
  EXPECT_EQ(report.ran, 3);
  EXPECT_EQ(report.skipped, 1);
  EXPECT_EQ(Lines(dir / "trace"),
            (std::vector<std::string>{"a start", "a end", "c start", "c end", "d start", "d end"}));
  // Each job got its thread count and its own log.
  EXPECT_EQ(Lines(dir / "logs" / "d.log"), std::vector<std::string>{"threads 1"});
  EXPECT_FALSE(fs::exists(dir / "logs" / "b.log"));
}

TEST(LocalExecutor, RunsIndependentJobsTogetherUpToJobs) {
  const fs::path dir = FreshDir("parallel");
  JobGraph graph;
  graph.jobs = {ShellJob("a", {}, dir), ShellJob("b", {}, dir)};
  ExecutorOptions options;
  options.jobs = 2;
  options.show_progress = false;
  RunJobGraph(graph, dir, options);
  const auto trace = Lines(dir / "trace");
  ASSERT_EQ(trace.size(), 4u);
  // Both started before either ended (each sleeps 0.2 s after its start line).
  EXPECT_EQ(trace[0].substr(2), "start");
  EXPECT_EQ(trace[1].substr(2), "start");

  fs::remove(dir / "trace");
  options.jobs = 1;
  RunJobGraph(graph, dir, options);
  EXPECT_EQ(Lines(dir / "trace"), (std::vector<std::string>{"a start", "a end", "b start", "b end"}));
}

// Ctrl-C (SIGINT to the driver): the running job gets SIGINT and may save before it stops,
// the driver waits for it, starts nothing more and reports the interruption; a rerun
// resumes. The driver's previous SIGINT handling is restored afterwards.
TEST(LocalExecutor, SigintStopsTheRunAfterTheRunningJobsSavedAndStartsNothingMore) {
  const fs::path dir = FreshDir("interrupt");
  GraphJob slow;
  slow.id = "slow";
  slow.kind = "k";
  slow.argv = {"/bin/sh", "-c",
               "trap 'echo saved > " + (dir / "slow.saved").string() + "; exit 3' INT; touch " +
                   (dir / "slow.started").string() + "; while :; do sleep 0.05; done",
               "sh"};
  slow.log = dir / "logs" / "slow.log";
  JobGraph graph;
  graph.jobs = {slow, ShellJob("after", {"slow"}, dir), ShellJob("other", {}, dir)};
  ExecutorOptions options;
  options.jobs = 1;
  options.show_progress = false;
  struct sigaction before {};
  ::sigaction(SIGINT, nullptr, &before);
  std::thread interrupter([&] {
    for (int i = 0; i < 400 && !fs::exists(dir / "slow.started"); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    ::kill(::getpid(), SIGINT);
  });
  const std::string message = GraphError(graph, dir, options, "the interruption");
  interrupter.join();
  EXPECT_NE(message.find("interrupted by SIGINT after 0 of 3 jobs (stopped: slow)"), std::string::npos) << message;
  EXPECT_NE(message.find("rerun the same command to resume"), std::string::npos) << message;
  EXPECT_EQ(Lines(dir / "slow.saved"), std::vector<std::string>{"saved"});  // it got the signal and saved
  EXPECT_FALSE(fs::exists(dir / "trace")) << "a job started after the interruption";
  struct sigaction after {};
  ::sigaction(SIGINT, nullptr, &after);
  EXPECT_EQ(after.sa_handler, before.sa_handler);
}

TEST(LocalExecutor, AFailedJobIsReportedWithItsLogAndItsDependentsDoNotRun) {
  const fs::path dir = FreshDir("failure");
  JobGraph graph;
  graph.jobs = {ShellJob("a", {}, dir, 3), ShellJob("b", {"a"}, dir)};
  ExecutorOptions options;
  options.show_progress = false;
  const std::string what = GraphError(graph, dir, options, "a failing job");
  EXPECT_NE(what.find("job 'a' failed (exit status 3)"), std::string::npos) << what;
  EXPECT_NE(what.find((dir / "logs" / "a.log").string()), std::string::npos) << what;
  EXPECT_EQ(Lines(dir / "trace"), (std::vector<std::string>{"a start", "a end"}));
}

// A failure cancels what depends on it (transitively) and nothing else: the independent
// jobs of a sweep still run, and the run reports the failure and the cancelled jobs at the end.
TEST(LocalExecutor, AFailedJobCancelsItsDependentsAndTheIndependentJobsStillRun) {
  const fs::path dir = FreshDir("cancel");
  JobGraph graph;
  graph.jobs = {ShellJob("a", {}, dir, 3), ShellJob("b", {"a"}, dir), ShellJob("c", {"b"}, dir),
                ShellJob("d", {}, dir),    ShellJob("e", {"d"}, dir), ShellJob("f", {"a", "e"}, dir)};
  for (int jobs : {1, 2}) {
    fs::remove(dir / "trace");
    ExecutorOptions options;
    options.jobs = jobs;
    options.show_progress = false;
    const std::string what = GraphError(graph, dir, options, "a failing job");
    EXPECT_NE(what.find("job 'a' failed (exit status 3)"), std::string::npos) << what;
    EXPECT_NE(what.find("not started because a job they need failed: b, c, f"), std::string::npos) << what;
    auto trace = Lines(dir / "trace");
    std::sort(trace.begin(), trace.end());
    EXPECT_EQ(trace, (std::vector<std::string>{"a end", "a start", "d end", "d start", "e end", "e start"}))
        << "jobs " << jobs;
  }
}

TEST(SlurmOptions, FileOverridesDefaultsAndUnknownKeysNameFileAndLine) {
  const fs::path dir = FreshDir("yaml");
  const SlurmOptions defaults = LoadSlurmOptions("");
  EXPECT_EQ(defaults.For("train").cpus, 4);
  EXPECT_EQ(defaults.For("no-such-kind").cpus, 1);
  WriteFileAtomically(dir / "slurm.yaml",
                      "partition: short\naccount: lab\nextra: [\"--constraint=avx512\"]\nmax_retries: 5\n"
                      "kinds:\n  train: {cpus: 8, time: \"04:00:00\"}\n");
  const SlurmOptions o = LoadSlurmOptions(dir / "slurm.yaml");
  EXPECT_EQ(o.partition, "short");
  EXPECT_EQ(o.account, "lab");
  EXPECT_EQ(o.extra, std::vector<std::string>{"--constraint=avx512"});
  EXPECT_EQ(o.max_retries, 5);
  EXPECT_EQ(o.For("train").cpus, 8);
  EXPECT_EQ(o.For("train").time, "04:00:00");
  EXPECT_EQ(o.For("train").mem, defaults.For("train").mem);  // not given: the default kept

  WriteFileAtomically(dir / "bad.yaml", "partition: short\nkinds:\n  train: {cpu: 8}\n");
  try {
    LoadSlurmOptions(dir / "bad.yaml");
    FAIL() << "an unknown key was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 3u);
    EXPECT_EQ(e.field(), "kinds.train.cpu");
    EXPECT_NE(std::string(e.what()).find("bad.yaml"), std::string::npos);
  }
  WriteFileAtomically(dir / "type.yaml", "max_retries: many\n");
  EXPECT_THROW(LoadSlurmOptions(dir / "type.yaml"), InputError);
}

TEST(SlurmOptions, TheExampleConfigHoldsTheDefaults) {
  const SlurmOptions example = LoadSlurmOptions(fs::path(TERRAFE_SOURCE_DIR) / "configs" / "slurm.yaml");
  const SlurmOptions defaults = LoadSlurmOptions("");
  EXPECT_EQ(example.max_retries, defaults.max_retries);
  EXPECT_EQ(example.poll_s, defaults.poll_s);
  ASSERT_EQ(example.kinds.size(), defaults.kinds.size());
  for (const auto& [kind, r] : defaults.kinds) {
    EXPECT_EQ(example.For(kind).cpus, r.cpus) << kind;
    EXPECT_EQ(example.For(kind).mem, r.mem) << kind;
    EXPECT_EQ(example.For(kind).time, r.time) << kind;
  }
}

TEST(SlurmScript, OneArrayTaskPerJobWithTheKindsResources) {
  const fs::path dir = FreshDir("script");
  SlurmOptions options = LoadSlurmOptions("");
  options.partition = "gpu";
  options.qos = "long";
  options.extra = {"--exclusive"};
  const GraphJob a = ShellJob("train-fe-seed0", {}, dir), b = ShellJob("train-fe-seed1", {}, dir);
  const std::string script = SlurmScript("train", {&a, &b}, dir, options, 0);
  for (const char* line :
       {"#SBATCH --array=0-1\n", "#SBATCH --cpus-per-task=4\n", "#SBATCH --mem=8G\n", "#SBATCH --time=12:00:00\n",
        "#SBATCH --partition=gpu\n", "#SBATCH --qos=long\n", "#SBATCH --exclusive\n",
        "ids=( train-fe-seed0 train-fe-seed1 )\n", "--job-threads \"${SLURM_CPUS_PER_TASK:-1}\""}) {
    EXPECT_NE(script.find(line), std::string::npos) << line << "\n" << script;
  }
  EXPECT_EQ(script.find("--account"), std::string::npos);
}

// Every value of the configuration ends up in a bash script: hostile ones are refused
// with the file, the line and the key; none reaches the script.
TEST(SlurmOptions, ValuesThatCouldBreakOutOfTheScriptAreRefused) {
  const fs::path dir = FreshDir("yaml-hostile");
  struct Case {
    std::string yaml, field;
    std::size_t line;
  };
  const std::vector<Case> cases = {
      {"partition: \"p1\\ntouch PWNED\"\n", "partition", 1},
      {"\naccount: \"a b\"\n", "account", 2},
      {"qos: \"q'\"\n", "qos", 1},
      {"qos: \"\\x01\"\n", "qos", 1},
      {"extra:\n  - \"--ok\"\n  - \"--x\\ntouch PWNED\"\n", "extra", 3},
      {"extra: [\"--constraint=a b\"]\n", "extra", 1},
      {"extra: [\"touch PWNED\"]\n", "extra", 1},
      {"extra: [\"--output=/tmp/elsewhere\"]\n", "extra", 1},
      {"extra: [\"--wrap=touch PWNED\"]\n", "extra", 1},
      {"kinds:\n  train: {mem: \"8G\\ntouch PWNED\"}\n", "kinds.train.mem", 2},
      {"kinds:\n  train: {time: \"1:00 ; touch PWNED\"}\n", "kinds.train.time", 2},
      {"defaults: {time: \"$(touch PWNED)\"}\n", "defaults.time", 1},
      {"kinds:\n  \"train\\nx\": {cpus: 2}\n", "kinds.train\nx", 2},
  };
  for (const auto& c : cases) {
    WriteFileAtomically(dir / "s.yaml", c.yaml);
    try {
      LoadSlurmOptions(dir / "s.yaml");
      ADD_FAILURE() << "accepted:\n" << c.yaml;
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), c.field) << c.yaml << e.what();
      EXPECT_EQ(e.line(), c.line) << c.yaml << e.what();
      EXPECT_EQ(e.file(), (dir / "s.yaml").string());
    }
  }
  WriteFileAtomically(dir / "s.yaml",
                      "partition: p1,p2\naccount: my-lab.x\nqos: normal\nextra: [\"--constraint=avx512&ib\", "
                      "\"--exclusive\", \"--mail-type=FAIL\"]\nkinds:\n  train: {mem: 16G, time: \"2-00:00:00\"}\n");
  const SlurmOptions o = LoadSlurmOptions(dir / "s.yaml");
  EXPECT_EQ(o.partition, "p1,p2");
  EXPECT_EQ(o.For("train").time, "2-00:00:00");
}

// Options set in code are checked again when the script is written; job ids are quoted.
TEST(SlurmScript, RefusesHostileOptionsAndQuotesTheJobIds) {
  const fs::path dir = FreshDir("script-hostile");
  const GraphJob a = ShellJob("collect-it's $(x)", {}, dir);
  for (auto set : std::vector<std::function<void(SlurmOptions&)>>{
           [](SlurmOptions& o) { o.partition = "p1\ntouch PWNED"; },
           [](SlurmOptions& o) { o.account = "`touch PWNED`"; },
           [](SlurmOptions& o) { o.extra = {"--x\ntouch PWNED"}; },
           [](SlurmOptions& o) { o.kinds["collect"].mem = "2G\ntouch PWNED"; },
           [](SlurmOptions& o) { o.kinds["collect"].time = "1:00\n"; }}) {
    SlurmOptions options = LoadSlurmOptions("");
    set(options);
    EXPECT_THROW(SlurmScript("collect", {&a}, dir, options, 0), OptionsError);
  }
  EXPECT_THROW(SlurmScript("collect", {&a}, dir / "a\nb", LoadSlurmOptions(""), 0), OptionsError);
  const std::string script = SlurmScript("collect", {&a}, dir, LoadSlurmOptions(""), 0);
  EXPECT_NE(script.find("ids=( 'collect-it'\\''s $(x)' )\n"), std::string::npos) << script;
  EXPECT_NE(script.find("  'collect-it'\\''s $(x)') log="), std::string::npos) << script;
}

// YAML that reads differently from how it looks: a key given twice (the second was
// ignored), a second document (ignored), tags (`!!str 16` read as 16).
TEST(SlurmOptions, DuplicateKeysSecondDocumentsAndTagsAreRefused) {
  const fs::path dir = FreshDir("yaml-strict");
  struct Case {
    std::string yaml, field, reason;
    std::size_t line;
  };
  const std::vector<Case> cases = {
      {"max_retries: 1\npoll_s: 2\nmax_retries: 5\n", "max_retries", "duplicate key (first given on line 1)", 3},
      {"kinds:\n  train: {cpus: 2, cpus: 8}\n", "kinds.train.cpus", "duplicate key", 2},
      {"max_retries: 1\n---\nmax_retries: 5\n", "", "a second YAML document", 2},
      {"max_retries: !!str 16\n", "max_retries", "explicit YAML tags (!!str)", 1},
      {"max_retries: \"16\"\n", "max_retries", "quoted", 1},
      {"partition: !custom p1\n", "partition", "explicit YAML tags (!custom)", 1},
      {"defaults: &d {cpus: 2}\nkinds:\n  train: *d\n", "kinds.train", "aliases", 3},
  };
  for (const auto& c : cases) {
    WriteFileAtomically(dir / "s.yaml", c.yaml);
    try {
      LoadSlurmOptions(dir / "s.yaml");
      ADD_FAILURE() << "accepted:\n" << c.yaml;
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), c.field) << c.yaml << e.what();
      EXPECT_EQ(e.line(), c.line) << c.yaml << e.what();
      EXPECT_NE(e.reason().find(c.reason), std::string::npos) << c.yaml << e.what();
      EXPECT_NE(std::string(e.what()).find((dir / "s.yaml").string()), std::string::npos) << e.what();
    }
  }
}

// The Slurm executor against stand-ins for sbatch/squeue/scontrol/sacct (tests/experiments/
// fake_slurm: every array task runs at submission; afterok on a failed task cancels).
struct FakeSlurm {
  explicit FakeSlurm(const std::string& name) : dir(FreshDir(name)), state(dir / "slurm-state") {
    fs::create_directories(state);
    ::setenv("FAKE_SLURM_DIR", state.c_str(), 1);
    const fs::path bin = fs::path(TERRAFE_SOURCE_DIR) / "tests" / "experiments" / "fake_slurm";
    options.executor = "slurm";
    options.show_progress = false;
    options.slurm = LoadSlurmOptions("");
    options.slurm.sbatch = (bin / "sbatch").string();
    options.slurm.squeue = (bin / "squeue").string();
    options.slurm.scontrol = (bin / "scontrol").string();
    options.slurm.sacct = (bin / "sacct").string();
    options.slurm.poll_s = 0.01;
    options.slurm.shared_fs_grace_s = 0.5;
  }
  // A job that fails its first `fails` attempts, then writes its finished marker.
  GraphJob Job(const std::string& id, std::vector<std::string> needs, int fails = 0) const {
    GraphJob job;
    job.id = id;
    job.kind = "k" + id;
    job.needs = std::move(needs);
    const std::string d = (dir / "jobs" / id).string();
    job.argv = {"/bin/sh", "-c",
                "mkdir -p " + d + "; c=$(cat " + d + "/attempts 2>/dev/null || echo 0); c=$((c+1)); echo $c > " + d +
                    "/attempts; [ $c -gt " + std::to_string(fails) + " ] || exit 1; echo h > " + d + "/finished",
                "sh"};
    job.log = dir / "jobs" / id / "log.txt";
    return job;
  }
  int Attempts(const std::string& id) const { return std::stoi(ReadFile(dir / "jobs" / id / "attempts")); }
  fs::path dir, state;
  ExecutorOptions options;
};

TEST(SlurmExecutor, AFailedJobIsResubmittedAndItsDependentsWaitForIt) {
  FakeSlurm slurm("slurm-retry");
  JobGraph graph;
  graph.jobs = {slurm.Job("a", {}, 1), slurm.Job("b", {"a"})};
  slurm.options.slurm.max_retries = 1;
  const auto report = RunJobGraph(graph, slurm.dir, slurm.options);
  EXPECT_EQ(report.resubmitted, 1);
  EXPECT_EQ(slurm.Attempts("a"), 2);
  EXPECT_EQ(slurm.Attempts("b"), 1);
  // The stand-in runs a job at submission: a (fails), a again, then b once a is done.
  EXPECT_EQ(Lines(slurm.state / "submissions"), (std::vector<std::string>{"100 ", "101 ", "102 "}));
  EXPECT_TRUE(fs::exists(slurm.dir / "jobs" / "slurm.json"));
}

TEST(SlurmExecutor, AJobFailingBeyondItsRetriesStopsTheRunWithItsStateAndLog) {
  FakeSlurm slurm("slurm-fail");
  JobGraph graph;
  graph.jobs = {slurm.Job("a", {}, 99)};
  slurm.options.slurm.max_retries = 2;
  const std::string what = GraphError(graph, slurm.dir, slurm.options, "a job that always fails");
  EXPECT_NE(what.find("job 'a' failed on Slurm 3 time(s), last as 102_0 (FAILED, exit code 1:0)"), std::string::npos)
      << what;
  EXPECT_NE(what.find((slurm.dir / "jobs" / "a" / "log.txt").string()), std::string::npos) << what;
  EXPECT_EQ(slurm.Attempts("a"), 3);
}

// Slurm cancels the dependents of a job that failed (--kill-on-invalid-dep=yes): the driver
// neither resubmits them nor counts them as failures of their own; it names the failed job.
TEST(SlurmExecutor, TheDependentsOfAJobFailingBeyondItsRetriesAreCancelledNotRun) {
  FakeSlurm slurm("slurm-cancel");
  JobGraph graph;
  graph.jobs = {slurm.Job("a", {}, 99), slurm.Job("b", {"a"}), slurm.Job("c", {"b"})};
  slurm.options.slurm.max_retries = 1;
  const std::string what = GraphError(graph, slurm.dir, slurm.options, "a job that always fails");
  EXPECT_NE(what.find("job 'a' failed on Slurm 2 time(s)"), std::string::npos) << what;
  EXPECT_EQ(what.find("job 'b'"), std::string::npos) << what;
  EXPECT_EQ(slurm.Attempts("a"), 2);
  EXPECT_FALSE(fs::exists(slurm.dir / "jobs" / "b" / "attempts"));
  EXPECT_FALSE(fs::exists(slurm.dir / "jobs" / "c" / "attempts"));
}

TEST(SlurmExecutor, ARerunAdoptsAJobStillQueuedInsteadOfSubmittingItAgain) {
  FakeSlurm slurm("slurm-adopt");
  JobGraph graph;
  graph.jobs = {slurm.Job("a", {}), slurm.Job("b", {"a"})};
  // A killed driver had submitted a as 555_0; Slurm still runs it for two polls, then it finishes.
  WriteFileAtomically(slurm.dir / "jobs" / "slurm.json", R"({"jobs": {"a": {"slurm_id": "555_0", "attempt": 1}}})");
  WriteFileAtomically(slurm.state / "queue", "555_0|RUNNING|None\n");
  WriteFileAtomically(slurm.state / "queue_polls", "3\n");
  // (The stand-in runs b at once, so its afterok on 555_0 must already hold.)
  WriteFileAtomically(slurm.state / "555_0", "JobId=555_0 JobState=COMPLETED Reason=None ExitCode=0:0\n");
  WriteFileAtomically(slurm.state / "on_dequeue", "mkdir -p " + (slurm.dir / "jobs" / "a").string() + "; echo 1 > " +
                                                      (slurm.dir / "jobs" / "a" / "attempts").string() + "; echo h > " +
                                                      (slurm.dir / "jobs" / "a" / "finished").string() + "\n");
  const auto report = RunJobGraph(graph, slurm.dir, slurm.options);
  EXPECT_EQ(report.adopted, 1);
  EXPECT_EQ(report.submitted, 1);  // b only
  EXPECT_EQ(slurm.Attempts("a"), 1);
  EXPECT_EQ(Lines(slurm.state / "submissions"), (std::vector<std::string>{"100 555_0"}));
}

TEST(SlurmExecutor, AFinishedJobWhoseFilesNeverAppearIsASharedFileSystemError) {
  FakeSlurm slurm("slurm-shared");
  JobGraph graph;
  graph.jobs = {slurm.Job("a", {})};
  graph.jobs[0].argv = {"/bin/true"};  // completes, writes nothing where the driver looks
  const std::string what = GraphError(graph, slurm.dir, slurm.options, "a job whose files never appeared");
  EXPECT_NE(what.find("must be on a file system every node shares"), std::string::npos) << what;
}

TEST(ReproduceGraph, PaperPresetHasOneJobPerSceneModelSeedAndClosedLoopModel) {
  ReproduceRequest request;
  request.config = ReproducePreset("paper");
  request.out = FreshDir("paper");
  const JobGraph graph = ReproduceJobGraph(request, "/usr/bin/terrafe");
  EXPECT_NO_THROW(graph.Check());
  const auto counts = graph.CountByKind();
  EXPECT_EQ(counts.at("collect"), 8);
  EXPECT_EQ(counts.at("train"), 20);     // (FE, NODE) × 10 seeds
  EXPECT_EQ(counts.at("navigate"), 16);  // 4 models × 20 trials in blocks of 5
  EXPECT_EQ(counts.at("gather"), 3);     // collect, train, navigate
  for (const char* kind : {"eval", "adapt", "kstep", "compare", "timelapse", "report"}) {
    EXPECT_EQ(counts.at(kind), 1) << kind;
  }
  EXPECT_EQ(graph.jobs.size(), 8u + 20u + 16u + 3u + 6u);
  for (const auto& job : graph.jobs) {
    EXPECT_FALSE(job.done) << job.id;
    ASSERT_GE(job.argv.size(), 6u);
    EXPECT_EQ(job.argv[0], "/usr/bin/terrafe");
    EXPECT_EQ(job.argv[4], "--job");
    EXPECT_EQ(job.argv[5], job.id);
  }
  // Your logs: no collect jobs, no closed loop.
  request.data = {"/no/such/logs"};
  const auto own = ReproduceJobGraph(request, "/usr/bin/terrafe").CountByKind();
  EXPECT_EQ(own.count("collect"), 0u);
  EXPECT_EQ(own.count("navigate"), 0u);
  EXPECT_EQ(own.at("train"), 20);
}

const GraphJob& FindJob(const JobGraph& graph, const std::string& id) {
  for (const auto& job : graph.jobs) {
    if (job.id == id) return job;
  }
  throw std::runtime_error("no job " + id);
}

TEST(ReproduceGraph, ClosedLoopTrialsRunInBlocksThatTheComparisonGathers) {
  ReproduceRequest request;
  request.config.nav_trials = 5;
  request.config.nav_trials_per_job = 2;
  request.config.nav_models = {"fe", "unicycle"};
  request.out = FreshDir("nav-blocks");
  const JobGraph graph = ReproduceJobGraph(request, "/usr/bin/terrafe");
  EXPECT_NO_THROW(graph.Check());
  std::vector<std::string> nav;
  for (const auto& job : graph.jobs) {
    if (job.kind == "navigate") nav.push_back(job.id);
  }
  EXPECT_EQ(nav, (std::vector<std::string>{"navigate-FE-trials00-01", "navigate-FE-trials02-03",
                                           "navigate-FE-trials04-04", "navigate-unicycle-trials00-01",
                                           "navigate-unicycle-trials02-03", "navigate-unicycle-trials04-04"}));
  EXPECT_EQ(FindJob(graph, "navigate").needs, nav);
  EXPECT_EQ(FindJob(graph, "navigate-FE-trials02-03").needs, (std::vector<std::string>{"train"}));
  EXPECT_EQ(FindJob(graph, "navigate-unicycle-trials04-04").needs, (std::vector<std::string>{"collect"}));

  // One block per model (0, or at least the trials): the single job of runs before blocks,
  // so their records stay valid.
  for (int per_job : {0, 5, 9}) {
    request.config.nav_trials_per_job = per_job;
    const auto counts = ReproduceJobGraph(request, "/usr/bin/terrafe");
    EXPECT_NO_THROW(FindJob(counts, "navigate-FE")) << per_job;
    EXPECT_EQ(counts.CountByKind().at("navigate"), 2) << per_job;
  }
  request.config.nav_trials_per_job = -1;
  EXPECT_THROW(ReproduceJobGraph(request, "/usr/bin/terrafe"), Error);
}

TEST(ReproduceGraph, EachJobNamesTheFolderItWritesRelativeToTheOutputFolder) {
  ReproduceRequest request;
  request.config.nav_trials = 4;
  request.config.nav_trials_per_job = 2;
  request.config.nav_models = {"fe"};
  for (const std::string suffix : {"", "/"}) {  // --out with or without a trailing slash
    request.out = FreshDir("folders").string() + suffix;
    const JobGraph graph = ReproduceJobGraph(request, "/usr/bin/terrafe");
    EXPECT_EQ(FindJob(graph, "eval").folder, fs::path("eval")) << suffix;
    EXPECT_EQ(FindJob(graph, "timelapse").folder, fs::path("timelapse"));
    EXPECT_EQ(FindJob(graph, "train-fe-seed0").folder, fs::path("models/fe-seed0"));
    EXPECT_EQ(FindJob(graph, "navigate-FE-trials02-03").folder, fs::path("navigate/FE/trials02-03"));
    // The gather writes beside the blocks' folders, so its own lies above theirs.
    EXPECT_EQ(FindJob(graph, "navigate").folder, fs::path("navigate"));
    EXPECT_TRUE(FindJob(graph, "report").folder.empty());
    EXPECT_TRUE(FindJob(graph, "train").folder.empty());
    for (const auto& job : graph.jobs) EXPECT_TRUE(job.folder.is_relative()) << job.id;
  }
}

TEST(ReproduceConfigJson, ReadsBackWhatItWritesAndNamesUnknownKeys) {
  const ReproduceConfig paper = ReproducePreset("paper");
  const nlohmann::json j = paper;
  EXPECT_EQ(nlohmann::json(ReproduceConfigFromJson(j, "x.json")), j);
  nlohmann::json bad = j;
  bad["nav_trails"] = 3;
  try {
    ReproduceConfigFromJson(bad, "x.json");
    FAIL() << "an unknown key was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "nav_trails");
    EXPECT_EQ(e.file(), "x.json");
  }
  bad = j;
  bad["train_steps"] = "many";
  EXPECT_THROW(ReproduceConfigFromJson(bad, "x.json"), InputError);
}

// train_engine: written only when set (the paper preset's reproduce_config.json keeps its keys),
// read back, validated; the quick preset's sets it to native.
TEST(ReproduceConfigJson, TrainEngineIsWrittenOnlyWhenSetAndValidated) {
  const nlohmann::json paper = ReproducePreset("paper");
  EXPECT_FALSE(paper.contains("train_engine")) << paper.dump();
  const nlohmann::json quick = ReproducePreset("quick");
  EXPECT_EQ(quick.at("train_engine"), "native");
  EXPECT_EQ(quick.at("train_steps"), 1500);
  EXPECT_EQ(nlohmann::json(ReproduceConfigFromJson(quick, "q.json")), quick);
  // An older quick configuration (no key): the trainer preset's engine, as before.
  nlohmann::json old = quick;
  old.erase("train_engine");
  EXPECT_EQ(ReproduceConfigFromJson(old, "q.json").train_engine, "");
  nlohmann::json bad = quick;
  bad["train_engine"] = "cuda";
  try {
    ReproduceConfigFromJson(bad, "q.json");
    FAIL() << "train_engine 'cuda' was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "q.json");
    EXPECT_NE(std::string(e.what()).find("train_engine"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace terrafe::experiments
