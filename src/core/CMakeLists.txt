# libcrypto (libssl-dev) for SHA-256 integrity hashes (core/hash.h).
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
terrafe_add_library(core
  SOURCES body_frame.cpp error.cpp file_io.cpp options.cpp progress.cpp se2.cpp sha256.cpp
  DEPS Eigen3::Eigen Threads::Threads
  PRIVATE_DEPS OpenSSL::Crypto)
