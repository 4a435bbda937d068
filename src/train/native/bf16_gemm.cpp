// Hand AVX-512 bf16 GEMM (bf16_gemm.h). A register-blocked microkernel of kRows (8) rows ×
// kVectors (3) × 16 columns: per K pair it loads kVectors words-vectors of packed B, broadcasts
// one 32-bit pair of each A row and issues kRows × kVectors vdpbf16ps into fp32
// accumulators that stay in registers over the whole K; the epilogue then adds C / the
// bias, applies ReLU and stores fp32 or bf16 (vcvtneps2bf16: round to nearest even).
// Loop order: column blocks outside (the block's B panel, ≤ 35 KB at K = 362, stays in
// L1), row blocks inside.
#include "bf16_gemm.h"

#include <immintrin.h>

#include <algorithm>
#include <cstring>

namespace terrafe::train::bf16_gemm {

bool Supported() {
  static const bool supported = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                                __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bf16");
  return supported;
}

#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw,avx512vl,avx512dq,avx512bf16")
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"  // GCC 12, the masked intrinsics

namespace {

// 8 rows × 48 columns: 24 accumulators + 3 B vectors of the 32 zmm registers; per K pair 3
// loads and 8 broadcasts feed 24 vdpbf16ps (on Zen 5 at 256 × 128 × 128 as fast as or
// faster than 6 × 64 within the machine's noise; 12 × 32 and 24-row blocks for N = 6 were
// no faster).
constexpr int kRows = 8;
constexpr int kVectors = 3;

inline __mmask16 ColumnMask(int valid) {
  return valid >= 16 ? static_cast<__mmask16>(0xffff)
                     : (valid <= 0 ? static_cast<__mmask16>(0) : static_cast<__mmask16>((1u << valid) - 1u));
}

inline __m512i Broadcast32(const std::uint16_t* p) {
  std::uint32_t word;
  std::memcpy(&word, p, sizeof(word));
  return _mm512_set1_epi32(static_cast<int>(word));
}

inline __m512 Dot(__m512 acc, __m512i a, __m512i b) {
  return _mm512_dpbf16_ps(acc, (__m512bh)a, (__m512bh)b);
}

// One block: rows i0 .. i0 + MR − 1 of C, columns j0 .. j0 + cols − 1 (cols ≤ 16 NV).
// a: A's first pair of row i0; a_row / a_pair: the entry strides between rows and between
// pairs. b: packed B's pair 0 at column j0; b_pair: entries between pairs. pairs: the full
// pairs of K; half: one more K entry, alone (odd K in the row-major A layout).
template <int MR, int NV>
void Block(const std::uint16_t* a, std::ptrdiff_t a_row, std::ptrdiff_t a_pair, const std::uint16_t* b,
           std::ptrdiff_t b_pair, int pairs, bool half, const Output& out, int i0, int j0, int cols) {
  __m512 acc[MR][NV];
#pragma GCC unroll 8
  for (int m = 0; m < MR; ++m) {
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[m][v] = _mm512_setzero_ps();
  }
  for (int p = 0; p < pairs; ++p) {
    const std::uint16_t* bp = b + p * b_pair;
    __m512i bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = _mm512_loadu_si512(bp + 32 * v);
    const std::uint16_t* ap = a + p * a_pair;
#pragma GCC unroll 8
    for (int m = 0; m < MR; ++m) {
      const __m512i av = Broadcast32(ap + m * a_row);
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[m][v] = Dot(acc[m][v], av, bv[v]);
    }
  }
  if (half) {
    const std::uint16_t* bp = b + pairs * b_pair;
    __m512i bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = _mm512_loadu_si512(bp + 32 * v);
    const std::uint16_t* ap = a + pairs * a_pair;
#pragma GCC unroll 8
    for (int m = 0; m < MR; ++m) {
      const __m512i av = _mm512_set1_epi32(static_cast<int>(ap[m * a_row]));
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[m][v] = Dot(acc[m][v], av, bv[v]);
    }
  }
  __mmask16 mask[NV];
  __m512 bias[NV];
#pragma GCC unroll 4
  for (int v = 0; v < NV; ++v) {
    mask[v] = ColumnMask(cols - 16 * v);
    bias[v] = out.bias != nullptr ? _mm512_maskz_loadu_ps(mask[v], out.bias + j0 + 16 * v) : _mm512_setzero_ps();
  }
#pragma GCC unroll 8
  for (int m = 0; m < MR; ++m) {
    const std::ptrdiff_t row = static_cast<std::ptrdiff_t>(i0 + m) * out.ldc + j0;
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      __m512 r = acc[m][v];
      if (out.accumulate) {
        float* c = out.f32 + row + 16 * v;
        _mm512_mask_storeu_ps(c, mask[v], _mm512_add_ps(_mm512_maskz_loadu_ps(mask[v], c), r));
        continue;
      }
      if (out.bias != nullptr) r = _mm512_add_ps(r, bias[v]);
      if (out.relu) r = _mm512_max_ps(r, _mm512_setzero_ps());
      if (out.f32 != nullptr) {
        _mm512_mask_storeu_ps(out.f32 + row + 16 * v, mask[v], r);
      } else {
        const __m256i h = (__m256i)_mm512_cvtneps_pbh(r);
        _mm256_mask_storeu_epi16(out.bf16 + row + 16 * v, mask[v], h);
      }
    }
  }
}

using BlockFn = void (*)(const std::uint16_t*, std::ptrdiff_t, std::ptrdiff_t, const std::uint16_t*, std::ptrdiff_t,
                         int, bool, const Output&, int, int, int);

template <int MR>
BlockFn PickVectors(int nv) {
  static_assert(kVectors == 3, "PickVectors lists the vector counts 1..kVectors");
  switch (nv) {  // nv = ⌈cols / 16⌉ ≤ kVectors (Gemm's column blocks)
    case 1: return Block<MR, 1>;
    case 2: return Block<MR, 2>;
    default: return Block<MR, kVectors>;
  }
}

BlockFn Pick(int rows, int nv) {
  static_assert(kRows <= 8, "Pick lists the row counts 1..8");
  switch (rows) {
    case 1: return PickVectors<1>(nv);
    case 2: return PickVectors<2>(nv);
    case 3: return PickVectors<3>(nv);
    case 4: return PickVectors<4>(nv);
    case 5: return PickVectors<5>(nv);
    case 6: return PickVectors<6>(nv);
    case 7: return PickVectors<7>(nv);
    default: return PickVectors<8>(nv);
  }
}

}  // namespace

void PackPairs(const std::uint16_t* x, int rows, int cols, int ld, std::uint16_t* out) {
  const int npad = PaddedColumns(cols);
  const int pairs = (rows + 1) / 2;
  for (int p = 0; p < pairs; ++p) {
    const std::uint16_t* r0 = x + static_cast<std::ptrdiff_t>(2 * p) * ld;
    const std::uint16_t* r1 = 2 * p + 1 < rows ? r0 + ld : nullptr;
    std::uint16_t* o = out + static_cast<std::ptrdiff_t>(p) * npad * 2;
    for (int n0 = 0; n0 < npad; n0 += 16) {
      const __mmask16 mask = ColumnMask(cols - n0);
      const __m512i lo = _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(mask, r0 + n0));
      const __m512i hi =
          r1 != nullptr ? _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(mask, r1 + n0)) : _mm512_setzero_si512();
      _mm512_storeu_si512(o + 2 * n0, _mm512_or_si512(lo, _mm512_slli_epi32(hi, 16)));
    }
  }
}

void PackPairsTransposed(const std::uint16_t* x, int rows, int cols, int ld, std::uint16_t* out) {
  const int npad = PaddedColumns(cols);
  const int pairs = (rows + 1) / 2;
  for (int p = 0; p < pairs; ++p) {
    std::uint16_t* o = out + static_cast<std::ptrdiff_t>(p) * npad * 2;
    const bool second = 2 * p + 1 < rows;
    for (int n = 0; n < npad; ++n) {
      const std::uint16_t* r = x + static_cast<std::ptrdiff_t>(n) * ld + 2 * p;
      o[2 * n] = n < cols ? r[0] : 0;
      o[2 * n + 1] = n < cols && second ? r[1] : 0;
    }
  }
}

void Gemm(const MatrixA& a, const std::uint16_t* b_packed, int m, int n, int k, const Output& out) {
  const std::ptrdiff_t b_pair = 2 * static_cast<std::ptrdiff_t>(PaddedColumns(n));
  const std::ptrdiff_t a_row = a.packed ? 2 : a.ld;
  const std::ptrdiff_t a_pair = a.packed ? 2 * static_cast<std::ptrdiff_t>(PaddedColumns(m)) : 2;
  const int pairs = a.packed ? (k + 1) / 2 : k / 2;
  const bool half = !a.packed && (k % 2) == 1;
  constexpr int kBlockColumns = 16 * kVectors;
  for (int j0 = 0; j0 < n; j0 += kBlockColumns) {
    const int cols = std::min(kBlockColumns, n - j0);
    const int nv = (cols + 15) / 16;
    const BlockFn full = Pick(kRows, nv);
    int i0 = 0;
    for (; i0 + kRows <= m; i0 += kRows) {
      full(a.data + i0 * a_row, a_row, a_pair, b_packed + 2 * j0, b_pair, pairs, half, out, i0, j0, cols);
    }
    if (i0 < m) {
      Pick(m - i0, nv)(a.data + i0 * a_row, a_row, a_pair, b_packed + 2 * j0, b_pair, pairs, half, out, i0, j0, cols);
    }
  }
}

#pragma GCC diagnostic pop
#pragma GCC pop_options

}  // namespace terrafe::train::bf16_gemm
