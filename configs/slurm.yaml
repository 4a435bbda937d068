# Resources of `terrafe reproduce --executor slurm --slurm-config configs/slurm.yaml`.
# Every key is optional; these values are the built-in defaults (experiments/job_graph.h),
# sized for `--preset paper` (see docs/slurm.md for the CPU-hours of each job kind).
# Unknown keys and wrong types are errors naming this file, the line and the key.

# Passed to every sbatch as --partition / --account / --qos when given.
# partition: compute
# account: my-lab
# qos: normal

# More sbatch options for every job: long options, --name or --name=value.
# Every value here becomes part of a bash script, so each is checked (names of letters,
# digits and _ . + -; no spaces, quotes or control characters), and a key given twice,
# a second document or a YAML tag (!!str) is an error too.
# extra: ["--constraint=avx512", "--mail-type=FAIL"]

max_retries: 2   # resubmissions of a failed job (timeout, node failure, out of memory, ...)
poll_s: 5        # seconds between two squeue polls of the driver

# For every kind, before the per-kind entries below (uncomment to set all at once):
# defaults: {cpus: 1, mem: 2G, time: "00:30:00"}

# Per job kind: cpus (sbatch --cpus-per-task; also the job's thread count), mem (--mem),
# time (--time). A kind not listed gets the defaults above (gather and report: 1 CPU).
kinds:
  collect:   {cpus: 1, mem: 2G, time: "00:30:00"}   # one per scene
  train:     {cpus: 4, mem: 8G, time: "12:00:00"}   # one per model x seed
  eval:      {cpus: 4, mem: 8G, time: "02:00:00"}
  adapt:     {cpus: 2, mem: 4G, time: "01:00:00"}
  kstep:     {cpus: 4, mem: 8G, time: "02:00:00"}
  timelapse: {cpus: 1, mem: 2G, time: "00:30:00"}
  compare:   {cpus: 2, mem: 4G, time: "02:00:00"}
  navigate:  {cpus: 8, mem: 8G, time: "06:00:00"}   # one per closed-loop model x block of trials
