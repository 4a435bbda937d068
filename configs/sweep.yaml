# `terrafe sweep configs/sweep.yaml --out out/sweep [--jobs N | --executor slurm ...]`:
# every combination of the grid's values is one variant (v00, v01, ...), trained for every
# model and seed; sweep.csv has one row per run. Keys: experiments/sweep.h.
data: [../shared/data/jackal-bluebonnet]   # run folders or folders of runs
train_scenes: [grass, gravel]
preset: quick                              # trainer preset: smoke | quick | paper
models: [fe, node]
seeds: [0, 1, 2]
grid:                                      # trainer options (train's JSON keys), each a list
  learning_rate: [1.0e-3, 3.0e-4]
  functions_per_batch: [8, 32]
