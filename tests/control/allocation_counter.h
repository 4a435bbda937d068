#pragma once
// Heap-allocation counting for the "no allocation in the control loop" tests of
// test_control, below operator new: the malloc family is interposed (ASan builds: the
// sanitizer's allocation hooks), defined once in rollout_engine_alloc_test.cpp; any test
// of this binary may use this API (e.g. an MPPI step through the oneDNN engine).
//
// Each allocation made while counting, by any thread, is attributed by its call stack:
// made inside oneDNN (libdnnl: its execute() builds a transient argument map per
// primitive call, which the public API cannot avoid), inside the OpenMP runtime, or by
// everything else (terrafe, the standard library, Eigen ...).

namespace terrafe::testing {

struct AllocationCounts {
  long total = 0;
  long onednn = 0;       // called from libdnnl
  long openmp = 0;       // called from libgomp
  long other = 0;        // terrafe and everything else: must be 0 in a hot loop
  long outstanding = 0;  // allocations minus frees while counting
};

void StartCountingAllocations();
AllocationCounts StopCountingAllocations();

}  // namespace terrafe::testing
