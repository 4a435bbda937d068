#pragma once
// What fuzz_checkpoint_pt and its seed writer share: the architecture every input is read
// as (the seeds are weights of it), k = 3 bases of hidden widths [16, 16] (as the
// checkpoint tests' SmallFe): 1,554 floats, a weights file of about 9 kB.

#include "terrafe/models/checkpoint.h"
#include "terrafe/models/model_config.h"

namespace terrafe::fuzz {

inline models::CheckpointManifest PtHarnessManifest() {
  models::CheckpointManifest manifest;
  manifest.model.num_bases = 3;
  manifest.model.hidden = {16, 16};
  manifest.weights_file = "weights-0.pt";
  return manifest;
}

}  // namespace terrafe::fuzz
