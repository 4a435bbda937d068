#pragma once
// Hand AVX-512 bf16 GEMM for the native training engine (internal to train/): C = A · B
// with bf16 inputs, fp32 accumulation in registers (`vdpbf16ps`, AVX512_BF16), and an
// epilogue (accumulate into C, + bias, ReLU, fp32 or bf16 round-to-nearest-even output).
//
// vdpbf16ps multiplies pairs of bf16 along K: every operand is read as 32-bit words that
// hold two consecutive K entries. B is always "pair-packed" (PackPairs / PackPairsTransposed):
// [ceil(K/2)][PaddedColumns(N)] words, word (p, n) = (B[2p][n], B[2p+1][n]), zero beyond K
// and N. A is read either row-major ([M, K] bf16, row stride lda, its pairs contiguous) or
// pair-packed itself (the transpose of a row-major matrix: dW += Xᵀ·dA reads X [K, M] as
// the pairs of PackPairs(X)).
//
// Run only where Supported(): the kernels are compiled for AVX-512 (target pragmas) and
// every call checks nothing. Products run in a fixed order: deterministic.
#include <cstddef>
#include <cstdint>

namespace terrafe::train::bf16_gemm {

// CPUID: avx512f, avx512bw, avx512vl and avx512_bf16.
bool Supported();

// Columns of a pair-packed matrix: N rounded up to 16 (one zmm of fp32 lanes).
inline int PaddedColumns(int n) { return (n + 15) / 16 * 16; }
// uint16 entries of a pair-packed [K, N]: ceil(K/2) × PaddedColumns(N) × 2.
inline std::size_t PackedSize(int k, int n) {
  return static_cast<std::size_t>((k + 1) / 2) * static_cast<std::size_t>(PaddedColumns(n)) * 2;
}

// Pair-packs X [rows, cols] (row-major, row stride ld): out word (p, n) = (X[2p][n], X[2p+1][n]).
void PackPairs(const std::uint16_t* x, int rows, int cols, int ld, std::uint16_t* out);
// Pair-packs Xᵀ for X [cols, rows] row-major (row stride ld), i.e. B = Xᵀ with K = rows:
// out word (p, n) = (X[n][2p], X[n][2p+1]). For dH = dA·Wᵀ from W [in, out].
void PackPairsTransposed(const std::uint16_t* x, int rows, int cols, int ld, std::uint16_t* out);

// The A operand: row-major [M, K] (Rows) or pair-packed from a row-major [K, M] (Packed,
// the transpose: A = Xᵀ with X [K, M], `data` = PackPairs(X, K, M)).
struct MatrixA {
  const std::uint16_t* data = nullptr;
  bool packed = false;
  int ld = 0;  // Rows: the row stride in entries (unused when packed)
  static MatrixA Rows(const std::uint16_t* d, int ld) { return {d, false, ld}; }
  static MatrixA Packed(const std::uint16_t* d) { return {d, true, 0}; }
};

// Where C goes and what is done to it. Exactly one of f32 / bf16 is set. accumulate:
// C (fp32 only) += A·B; otherwise C = A·B (+ bias [N]) (then ReLU), written in fp32 or
// rounded to bf16 (nearest even).
struct Output {
  float* f32 = nullptr;
  std::uint16_t* bf16 = nullptr;
  int ldc = 0;
  bool accumulate = false;
  const float* bias = nullptr;
  bool relu = false;
};

// C [M, N] (op)= A [M, K] · B [K, N] with B = `b_packed` (PackPairs layout for K, N).
void Gemm(const MatrixA& a, const std::uint16_t* b_packed, int m, int n, int k, const Output& out);

}  // namespace terrafe::train::bf16_gemm
