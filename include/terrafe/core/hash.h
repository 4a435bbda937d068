#pragma once
// FNV-1a, 64 bit: a stable content hash (std::hash is not stable across runs or
// platforms) for data fingerprints, checkpoint weights and experiment configurations.

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>

namespace terrafe {

inline constexpr std::uint64_t kFnv1aOffset = 0xcbf29ce484222325ULL;

inline std::uint64_t Fnv1a64(std::string_view bytes, std::uint64_t hash = kFnv1aOffset) {
  for (const unsigned char c : bytes) {
    hash ^= c;
    hash *= 0x100000001b3ULL;
  }
  return hash;
}

// 16 lower-case hex digits.
inline std::string HexDigest(std::uint64_t hash) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(hash));
  return hex;
}

// SHA-256 (OpenSSL libcrypto) as 64 lower-case hex digits: the integrity hash of weights
// and optimizer state, where tampering must be detected and not only accidents. FNV-1a
// above stays for non-integrity uses (splits, data fingerprints, stage hashes).
std::string Sha256Hex(std::string_view bytes);
// Streams the file; throws IoError naming the file and the errno text.
std::string Sha256HexOfFile(const std::filesystem::path& path);

}  // namespace terrafe
