// make_bursty_log IN_RUN OUT_RUN [burst_period_s [seed [congested_fraction [flush_every_updates [row_spacing_s]]]]]:
// writes a bursty copy of a run folder (tests/data/bursty_log.h), for trying the loader on
// receive-time bursts by hand. congested_fraction < 1: bursts in some 5 s episodes only;
// flush_every_updates > 0: a logger that stalls and flushes every that many updates.
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>

#include "data/bursty_log.h"
#include "terrafe/data/log_io.h"

int main(int argc, char** argv) {
  if (argc < 3 || argc > 8) {
    std::fprintf(stderr, "usage: %s IN_RUN OUT_RUN [burst_period_s [seed [congested_fraction [flush_every_updates [row_spacing_s]]]]]\n",
                 argv[0]);
    return 2;
  }
  try {
    terrafe::data::testing::BurstSpec spec;
    if (argc > 3) spec.burst_period_s = std::stod(argv[3]);
    if (argc > 4) spec.seed = std::stoull(argv[4]);
    if (argc > 5) spec.congested_fraction = std::stod(argv[5]);
    if (argc > 6) spec.flush_every_updates = std::stoi(argv[6]);
    if (argc > 7) spec.row_spacing_s = std::stod(argv[7]);
    const auto clean = terrafe::data::ReadDrivingLog(argv[1]);
    terrafe::data::WriteDrivingLog(argv[2], terrafe::data::testing::MakeBurstyLog(clean, spec));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "make_bursty_log: %s\n", e.what());
    return 1;
  }
  return 0;
}
