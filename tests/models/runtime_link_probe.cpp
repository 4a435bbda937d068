// Links only terrafe::control (and what it brings): loads a runtime model and prints its
// k. runtime_binary_has_no_libtorch runs `ldd` on this binary.
#include <cstdio>

#include "terrafe/control/mppi.h"
#include "terrafe/models/runtime_model.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::printf("usage: runtime_link_probe MODEL_DIR (MppiOptions K = %d)\n", terrafe::control::MppiOptions{}.num_samples);
    return 2;
  }
  const auto model = terrafe::models::LoadModel(argv[1]);
  std::printf("k = %d\n", model.bases.num_bases());
  return 0;
}
