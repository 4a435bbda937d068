// The rollout engine's hand-written kernels: bf16 conversion, the fused K = 8 input layer
// and the split-bf16 rows of the AMX input layer (AVX-512; see rollout_kernels.h).
#include "rollout_kernels.h"

#include <immintrin.h>

#include <cstddef>
#include <cmath>
#include <cstring>

namespace terrafe::control::detail {

// fp32 -> bf16, round to nearest even, NaN kept NaN.
std::uint16_t ToBf16Scalar(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof(u));
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<std::uint16_t>((u >> 16) | 0x40u);
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<std::uint16_t>(u >> 16);
}

TERRAFE_AVX512_KERNEL void ToBf16Avx512(const float* src, std::uint16_t* dst,
                                                                                  std::size_t n) {
  std::size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m256bh packed = _mm512_cvtneps_pbh(_mm512_loadu_ps(src + i));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst + i), reinterpret_cast<const __m256i&>(packed));
  }
  for (; i < n; ++i) dst[i] = ToBf16Scalar(src[i]);
}

void ToBf16(const float* src, std::uint16_t* dst, std::size_t n, bool avx512bf16) {
  if (avx512bf16) {
    ToBf16Avx512(src, dst, n);
    return;
  }
  for (std::size_t i = 0; i < n; ++i) dst[i] = ToBf16Scalar(src[i]);
}

// One row of the K = 8 input layer for 16 outputs: relu(bias + Σ_c x[c] w[c]), in two
// accumulation chains to hide the FMA latency (the fp32/bf16 and the u8 kernels share it,
// so their pre-quantisation values are the same bits). The maskz max (all lanes) avoids
// GCC's maybe-uninitialized false positive.
TERRAFE_AVX512_INT8_KERNEL __attribute__((always_inline)) inline __m512 InputLayerRowRelu(const float* xr,
                                                                                           const __m512 (&w)[kIn],
                                                                                           __m512 bias) {
  __m512 a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[0]), w[0], bias);
  __m512 a1 = _mm512_mul_ps(_mm512_set1_ps(xr[1]), w[1]);
  a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[2]), w[2], a0);
  a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[3]), w[3], a1);
  a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[4]), w[4], a0);
  a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[5]), w[5], a1);
  a0 = _mm512_fmadd_ps(_mm512_set1_ps(xr[6]), w[6], a0);
  a1 = _mm512_fmadd_ps(_mm512_set1_ps(xr[7]), w[7], a1);
  return _mm512_maskz_max_ps(static_cast<__mmask16>(0xffff), _mm512_setzero_ps(), _mm512_add_ps(a0, a1));
}

// The registers of one block of 16 outputs from output o: the lane mask (short for the last
// block of a width that is not a multiple of 16), the bias and the 8 weight columns, which
// stay in registers while the rows stream through (both input-layer kernels).
struct InputLayerBlock {
  __mmask16 mask;
  __m512 bias;
  __m512 w[kIn];
};
TERRAFE_AVX512_INT8_KERNEL __attribute__((always_inline)) inline InputLayerBlock LoadInputLayerBlock(const float* wt,
                                                                                                    const float* b,
                                                                                                    int width, int o) {
  InputLayerBlock block;
  const int left = width - o;
  block.mask = static_cast<__mmask16>(left >= 16 ? 0xffffu : (1u << left) - 1u);
  block.bias = _mm512_maskz_loadu_ps(block.mask, b + o);
  for (int c = 0; c < kIn; ++c) {
    block.w[c] = _mm512_maskz_loadu_ps(block.mask, wt + static_cast<std::ptrdiff_t>(c) * width + o);
  }
  return block;
}

// The K = 8 input layer, hand-vectorised: out[r] = relu(b + W x[r]) for the stage
// inputs x [rows][8], written as fp32 or bf16 for the oneDNN layers that follow (fuses
// the activation and the bf16 conversion; oneDNN's matmul at K = 8 runs far below peak
// and bf16 would need an extra pass over its output). For each block of 16 outputs the
// 8 weight columns stay in registers while the rows stream through.
// wt: [8][width] (W transposed), b: [width]. ReLU as max(0, a) keeps NaN (vmaxps returns
// its second operand when either is NaN).
template <bool kBf16Out>
TERRAFE_AVX512_KERNEL void InputLayerAvx512(const float* x, int rows,
                                                                                      const float* wt, const float* b,
                                                                                      int width, void* out) {
  for (int o = 0; o < width; o += 16) {
    const InputLayerBlock block = LoadInputLayerBlock(wt, b, width, o);
    for (int r = 0; r < rows; ++r) {
      const __m512 h = InputLayerRowRelu(x + static_cast<std::ptrdiff_t>(r) * kIn, block.w, block.bias);
      const std::ptrdiff_t at = static_cast<std::ptrdiff_t>(r) * width + o;
      if constexpr (kBf16Out) {
        const __m256bh packed = _mm512_cvtneps_pbh(h);
        _mm256_mask_storeu_epi16(static_cast<std::uint16_t*>(out) + at, block.mask, reinterpret_cast<const __m256i&>(packed));
      } else {
        _mm512_mask_storeu_ps(static_cast<float*>(out) + at, block.mask, h);
      }
    }
  }
}

TERRAFE_AVX512_INT8_KERNEL void InputLayerU8Avx512(const float* x, int rows, const float* wt, const float* b, int width,
                                                    float inv_scale, std::uint8_t* out) {
  const __m512 scale = _mm512_set1_ps(inv_scale);
  for (int o = 0; o < width; o += 16) {
    const InputLayerBlock block = LoadInputLayerBlock(wt, b, width, o);
    for (int r = 0; r < rows; ++r) {
      const __mmask16 all = 0xffffu;
      const __m512 h = _mm512_mul_ps(InputLayerRowRelu(x + static_cast<std::ptrdiff_t>(r) * kIn, block.w, block.bias), scale);
      // Round to nearest even (the default MXCSR mode), then unsigned saturation: a
      // value ≥ 2^31 or NaN converts to 0x80000000, which saturates to 255.
      const __m128i q = _mm512_maskz_cvtusepi32_epi8(all, _mm512_maskz_cvtps_epi32(all, h));
      _mm_mask_storeu_epi8(out + static_cast<std::ptrdiff_t>(r) * width + o, block.mask, q);
    }
  }
}

void QuantizeU8(const float* src, std::uint8_t* dst, std::size_t n, float inv_scale) {
  for (std::size_t i = 0; i < n; ++i) {
    const float v = src[i] * inv_scale;
    dst[i] = !(v < 255.0f) ? std::uint8_t{255} : v > 0.0f ? static_cast<std::uint8_t>(std::nearbyint(v)) : std::uint8_t{0};
  }
}

// Rows of 8 floats -> rows of 32 bf16 [hi(8) lo(8) hi(8) lo(8)], hi = bf16(x),
// lo = bf16(x − hi): the split input of the AMX input layer (rows must be even-padded:
// the buffers hold capacity rows rounded up to 2).
TERRAFE_AVX512_KERNEL void SplitBf16Rows(const float* x, int rows,
                                                                                   std::uint16_t* z) {
  for (int r = 0; r < rows; r += 2) {
    const __mmask16 mask = static_cast<__mmask16>(r + 1 < rows ? 0xffffu : 0x00ffu);
    const __m512 v = _mm512_maskz_loadu_ps(mask, x + static_cast<std::ptrdiff_t>(r) * kIn);
    const __m256bh hi = _mm512_cvtneps_pbh(v);
    // The maskz forms (all lanes) avoid GCC's maybe-uninitialized false positive.
    const __mmask16 all = 0xffffu;
    const __m512 hi_f = _mm512_castsi512_ps(
        _mm512_maskz_slli_epi32(all, _mm512_maskz_cvtepu16_epi32(all, reinterpret_cast<const __m256i&>(hi)), 16));
    const __m256bh lo = _mm512_cvtneps_pbh(_mm512_sub_ps(v, hi_f));
    const __m256i h = reinterpret_cast<const __m256i&>(hi), l = reinterpret_cast<const __m256i&>(lo);
    for (int q = 0; q < 2 && r + q < rows; ++q) {
      const __m128i hq = q == 0 ? _mm256_castsi256_si128(h) : _mm256_extracti128_si256(h, 1);
      const __m128i lq = q == 0 ? _mm256_castsi256_si128(l) : _mm256_extracti128_si256(l, 1);
      auto* row = reinterpret_cast<__m128i*>(z + static_cast<std::ptrdiff_t>(r + q) * 32);
      _mm_storeu_si128(row + 0, hq);
      _mm_storeu_si128(row + 1, lq);
      _mm_storeu_si128(row + 2, hq);
      _mm_storeu_si128(row + 3, lq);
    }
  }
}

// A float rounded to bf16 (nearest even) and back, for the weight split.
float RoundToBf16(float f) {
  std::uint32_t u = 0;
  std::memcpy(&u, &f, sizeof(u));
  u += 0x7fffu + ((u >> 16) & 1u);
  u &= 0xffff0000u;
  float out = 0.0f;
  std::memcpy(&out, &u, sizeof(out));
  return out;
}

template TERRAFE_AVX512_KERNEL void InputLayerAvx512<false>(const float*, int, const float*, const float*, int, void*);
template TERRAFE_AVX512_KERNEL void InputLayerAvx512<true>(const float*, int, const float*, const float*, int, void*);

}  // namespace terrafe::control::detail
