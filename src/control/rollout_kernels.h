#pragma once
// Hand-written kernels of the rollout engine (internal to terrafe::control). The AVX-512
// ones must only be called on CPUs with avx512f/bw/vl/bf16 (the engine checks).

#include <cmath>
#include <cstddef>
#include <cstdint>

#include "terrafe/models/model_config.h"

namespace terrafe::control::detail {

// The target of the AVX-512 kernels (declaration and definition must agree).
#define TERRAFE_AVX512_KERNEL __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))

// The target of the int8 helpers (no bf16 instruction: VNNI CPUs without avx512_bf16).
#define TERRAFE_AVX512_INT8_KERNEL __attribute__((target("avx512f,avx512bw,avx512vl")))

inline constexpr int kIn = models::ModelConfig::kInputDim;  // [s (6), u (2)]

// fp32 -> bf16, round to nearest even, NaN kept NaN.
std::uint16_t ToBf16Scalar(float f);
// n values; avx512bf16: use the AVX-512 BF16 conversion instruction.
void ToBf16(const float* src, std::uint16_t* dst, std::size_t n, bool avx512bf16);
// The K = 8 input layer: out[r] = relu(b + W x[r]) for x [rows][8], as fp32 or bf16 (see
// the .cpp). wt: [8][width] (W transposed), b: [width]. NaN propagates.
template <bool kBf16Out>
TERRAFE_AVX512_KERNEL void InputLayerAvx512(const float* x, int rows, const float* wt, const float* b, int width, void* out);
// The K = 8 input layer quantised for the int8 layers that follow:
// out[r] = sat_u8(round(relu(b + W x[r]) · inv_scale)) (round to nearest even, clipped at
// 255; NaN gives 255 — the engine poisons non-finite samples anyway). As above otherwise.
TERRAFE_AVX512_INT8_KERNEL void InputLayerU8Avx512(const float* x, int rows, const float* wt, const float* b, int width,
                                                    float inv_scale, std::uint8_t* out);
// n values x ≥ 0 (a ReLU's output) -> sat_u8(round(x · inv_scale)), portable.
void QuantizeU8(const float* src, std::uint8_t* dst, std::size_t n, float inv_scale);
// Rows of 8 floats -> rows of 32 bf16 [hi lo hi lo] (the AMX input layer's split input);
// z holds rows rounded up to 2.
TERRAFE_AVX512_KERNEL void SplitBf16Rows(const float* x, int rows, std::uint16_t* z);
// A float rounded to bf16 (nearest even) and back.
float RoundToBf16(float f);

// One model input row [0, 0, 0, vx, vy, wz, v, w] from a state s [6] and a command u [2];
// returns false when any used value is non-finite.
inline bool FillModelInput(const float* s, const float* u, float* x) {
  x[0] = x[1] = x[2] = 0.0f;
  x[3] = s[3];
  x[4] = s[4];
  x[5] = s[5];
  x[6] = u[0];
  x[7] = u[1];
  return std::isfinite(s[3] + s[4] + s[5] + u[0] + u[1]);
}

}  // namespace terrafe::control::detail
