#pragma once
// Timing of training steps, for `terrafe bench train`: one step is what Train does per
// step (forward, backward, gradient clipping, Adam) without the batch sampling, the
// evaluations and the checkpoints; `options.engine` picks the engine (and
// options.bf16_matmuls the LibTorch trainer's bf16 mode).

#include <vector>

#include "terrafe/train/trainer.h"

namespace terrafe::train {

// Per timed step: wall seconds and CPU seconds of the whole process (all threads; on a
// shared machine the CPU time is the steadier measure of the work).
struct StepTimes {
  std::vector<double> wall_s;
  std::vector<double> cpu_s;
};

// `repetitions` steps (after one warm-up step) on one fixed batch of
// options.functions_per_batch × (example_points + query_points) synthetic transitions
// (seeded by options.seed), with options.num_threads threads (0: all cores).
// tile_rows: the native engine's points per tile (0: its default).
StepTimes TimeTrainingSteps(const TrainerOptions& options, int repetitions, int tile_rows = 0);

// FLOPs (2 × multiply-adds) of the matmuls of one step's forward and backward passes at
// options' batch, counted analytically, without recomputation: the work any engine must
// do (the native FE engine executes one extra forward pass, NativeEngine::FlopsPerStep).
double TrainingStepFlops(const TrainerOptions& options);

}  // namespace terrafe::train
