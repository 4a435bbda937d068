# libcrypto (libssl-dev) for SHA-256 integrity hashes (core/hash.h).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
# yaml-cpp for the strict YAML reading of configuration files (core/yaml.h).
find_package(yaml-cpp REQUIRED)
terrafe_add_library(core
  SOURCES body_frame.cpp error.cpp file_io.cpp folder_lock.cpp memory.cpp options.cpp planning_geometry.cpp progress.cpp rng.cpp se2.cpp statistics.cpp
          sha256.cpp thread_pool.cpp yaml.cpp
  DEPS Eigen3::Eigen Threads::Threads
  PRIVATE_DEPS OpenSSL::Crypto yaml-cpp)
# The portable sampler's arithmetic must not be fused into FMAs differently per target.
set_source_files_properties(rng.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
