// The hand AVX-512 bf16 GEMM of the native training engine (src/train/native/bf16_gemm.h)
// against a double-precision GEMM of the same bf16 inputs: fp32 accumulation of exact
// bf16 products stays within 1e-5 Σ|a||b| of it (K ≤ 362 terms, each rounding ≤ 2⁻²⁴ of
// the running sum). Sizes hit every edge: rows not a multiple of the 6-row block, columns
// not a multiple of the 64-column block or of 16, odd K (a lone last K entry), K = 1.
#include "native/bf16_gemm.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "terrafe/core/rng.h"

namespace terrafe::train::bf16_gemm {
namespace {

std::uint16_t ToBf16(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof(u));
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<std::uint16_t>(u >> 16);
}
double FromBf16(std::uint16_t b) {
  const std::uint32_t u = static_cast<std::uint32_t>(b) << 16;
  float f;
  std::memcpy(&f, &u, sizeof(f));
  return f;
}

std::vector<std::uint16_t> Random(std::size_t n, std::uint64_t seed) {
  Rng rng(seed);
  std::vector<std::uint16_t> v(n);
  for (auto& x : v) x = ToBf16(static_cast<float>(rng.Uniform(-1.0, 1.0)));
  return v;
}

struct Shape {
  int m, n, k;
};
// The engine's shapes (tile 256 × 128 × 128, the NODE's 362, the tiny tests' 16 → 12) and
// edge cases.
const std::vector<Shape> kShapes = {{256, 128, 128}, {256, 362, 362}, {128, 128, 256}, {7, 17, 5},   {1, 1, 1},
                                    {6, 64, 2},      {13, 65, 3},     {11, 12, 16},    {5, 200, 33}, {20, 16, 20}};

// Reference C = A · B (+ bias) in double, and Σ|a||b| per entry, from element accessors.
template <typename GetA, typename GetB>
void Reference(const Shape& s, GetA a, GetB b, const std::vector<float>* bias, std::vector<double>& c,
               std::vector<double>& magnitude) {
  c.assign(static_cast<std::size_t>(s.m) * s.n, 0.0);
  magnitude.assign(c.size(), 0.0);
  for (int i = 0; i < s.m; ++i) {
    for (int j = 0; j < s.n; ++j) {
      double sum = bias != nullptr ? (*bias)[static_cast<std::size_t>(j)] : 0.0, mag = 0.0;
      for (int p = 0; p < s.k; ++p) {
        sum += a(i, p) * b(p, j);
        mag += std::abs(a(i, p) * b(p, j));
      }
      c[static_cast<std::size_t>(i) * s.n + j] = sum;
      magnitude[static_cast<std::size_t>(i) * s.n + j] = mag;
    }
  }
}

class Bf16Gemm : public ::testing::TestWithParam<Shape> {
 protected:
  void SetUp() override {
    if (!Supported()) GTEST_SKIP() << "no avx512_bf16 on this CPU";
  }
};

// Y = A B (+ bias, ReLU), A row-major with a padded row stride, B pair-packed (PackPairs):
// the forward pass. Every output variant: fp32, fp32 + bias, bf16 + bias + ReLU, and
// accumulation into an existing C.
TEST_P(Bf16Gemm, RowMajorTimesPackedEqualsDoubleReference) {
  const Shape s = GetParam();
  const int lda = s.k + 3;
  const auto a = Random(static_cast<std::size_t>(s.m) * lda, 1);
  const auto b = Random(static_cast<std::size_t>(s.k) * s.n, 2);
  std::vector<float> bias(static_cast<std::size_t>(s.n));
  Rng rng(3);
  for (auto& x : bias) x = static_cast<float>(rng.Uniform(-0.5, 0.5));
  std::vector<std::uint16_t> packed(PackedSize(s.k, s.n), 0xffff);
  PackPairs(b.data(), s.k, s.n, s.n, packed.data());
  auto get_a = [&](int i, int p) { return FromBf16(a[static_cast<std::size_t>(i) * lda + p]); };
  auto get_b = [&](int p, int j) { return FromBf16(b[static_cast<std::size_t>(p) * s.n + j]); };
  std::vector<double> ref, ref_bias, mag;
  Reference(s, get_a, get_b, nullptr, ref, mag);
  Reference(s, get_a, get_b, &bias, ref_bias, mag);
  const int ldc = s.n + 5;
  const std::size_t c_size = static_cast<std::size_t>(s.m) * ldc;

  // fp32, no bias; the padding columns of C stay untouched.
  std::vector<float> c(c_size, 7.0f);
  Output plain;
  plain.f32 = c.data();
  plain.ldc = ldc;
  Gemm(MatrixA::Rows(a.data(), lda), packed.data(), s.m, s.n, s.k, plain);
  // fp32 + bias.
  std::vector<float> cb(c_size, 7.0f);
  Output with_bias = plain;
  with_bias.f32 = cb.data();
  with_bias.bias = bias.data();
  Gemm(MatrixA::Rows(a.data(), lda), packed.data(), s.m, s.n, s.k, with_bias);
  // bf16 + bias + ReLU.
  std::vector<std::uint16_t> ch(c_size, 0x7777);
  Output relu;
  relu.bf16 = ch.data();
  relu.ldc = ldc;
  relu.bias = bias.data();
  relu.relu = true;
  Gemm(MatrixA::Rows(a.data(), lda), packed.data(), s.m, s.n, s.k, relu);
  // C += A B onto C = 0.25.
  std::vector<float> acc(c_size, 0.25f);
  Output accumulate = plain;
  accumulate.f32 = acc.data();
  accumulate.accumulate = true;
  Gemm(MatrixA::Rows(a.data(), lda), packed.data(), s.m, s.n, s.k, accumulate);

  for (int i = 0; i < s.m; ++i) {
    for (int j = 0; j < ldc; ++j) {
      const std::size_t o = static_cast<std::size_t>(i) * ldc + j;
      if (j >= s.n) {
        ASSERT_EQ(c[o], 7.0f);
        ASSERT_EQ(cb[o], 7.0f);
        ASSERT_EQ(ch[o], 0x7777);
        ASSERT_EQ(acc[o], 0.25f);
        continue;
      }
      const std::size_t r = static_cast<std::size_t>(i) * s.n + j;
      const double bound = 1e-5 * (mag[r] + 1.0);
      ASSERT_NEAR(c[o], ref[r], bound) << i << "," << j;
      ASSERT_NEAR(cb[o], ref_bias[r], bound) << i << "," << j;
      ASSERT_NEAR(acc[o], ref[r] + 0.25, bound) << i << "," << j;
      // bf16 output: exactly the fp32 result (the same accumulation) after ReLU, rounded to
      // nearest even; so within 2⁻⁸ relative of the reference.
      ASSERT_EQ(ch[o], ToBf16(std::max(0.0f, cb[o]))) << i << "," << j;
      const double relu_ref = std::max(0.0, ref_bias[r]);
      ASSERT_NEAR(FromBf16(ch[o]), relu_ref, bound + std::abs(relu_ref) * std::ldexp(1.0, -8)) << i << "," << j;
    }
  }
}

// dX = dA Wᵀ with W [n, k] row-major packed by PackPairsTransposed: the backward data.
TEST_P(Bf16Gemm, TimesTransposedPackedEqualsDoubleReference) {
  const Shape s = GetParam();
  const auto a = Random(static_cast<std::size_t>(s.m) * s.k, 4);
  const int ldw = s.k + 1;
  const auto w = Random(static_cast<std::size_t>(s.n) * ldw, 5);  // [n, k]: B = Wᵀ
  std::vector<std::uint16_t> packed(PackedSize(s.k, s.n), 0xffff);
  PackPairsTransposed(w.data(), s.k, s.n, ldw, packed.data());
  std::vector<double> ref, mag;
  Reference(
      s, [&](int i, int p) { return FromBf16(a[static_cast<std::size_t>(i) * s.k + p]); },
      [&](int p, int j) { return FromBf16(w[static_cast<std::size_t>(j) * ldw + p]); }, nullptr, ref, mag);
  std::vector<float> c(static_cast<std::size_t>(s.m) * s.n, 7.0f);
  Output out;
  out.f32 = c.data();
  out.ldc = s.n;
  Gemm(MatrixA::Rows(a.data(), s.k), packed.data(), s.m, s.n, s.k, out);
  for (std::size_t r = 0; r < c.size(); ++r) ASSERT_NEAR(c[r], ref[r], 1e-5 * (mag[r] + 1.0)) << r;
}

// dW += Xᵀ dA with X [k, m] and dA [k, n], both pair-packed (PackPairs): the backward
// weights, accumulated twice as over two tiles.
TEST_P(Bf16Gemm, PackedTransposeTimesPackedAccumulatesDoubleReference) {
  const Shape s = GetParam();
  const auto x = Random(static_cast<std::size_t>(s.k) * s.m, 6);
  const auto da = Random(static_cast<std::size_t>(s.k) * s.n, 7);
  std::vector<std::uint16_t> xp(PackedSize(s.k, s.m), 0xffff), dap(PackedSize(s.k, s.n), 0xffff);
  PackPairs(x.data(), s.k, s.m, s.m, xp.data());
  PackPairs(da.data(), s.k, s.n, s.n, dap.data());
  std::vector<double> ref, mag;
  Reference(
      s, [&](int i, int p) { return FromBf16(x[static_cast<std::size_t>(p) * s.m + i]); },
      [&](int p, int j) { return FromBf16(da[static_cast<std::size_t>(p) * s.n + j]); }, nullptr, ref, mag);
  std::vector<float> c(static_cast<std::size_t>(s.m) * s.n, -1.0f);
  Output out;
  out.f32 = c.data();
  out.ldc = s.n;
  out.accumulate = true;
  Gemm(MatrixA::Packed(xp.data()), dap.data(), s.m, s.n, s.k, out);
  Gemm(MatrixA::Packed(xp.data()), dap.data(), s.m, s.n, s.k, out);
  for (std::size_t r = 0; r < c.size(); ++r) ASSERT_NEAR(c[r], 2.0 * ref[r] - 1.0, 2e-5 * (mag[r] + 1.0)) << r;
}

INSTANTIATE_TEST_SUITE_P(Shapes, Bf16Gemm, ::testing::ValuesIn(kShapes), [](const auto& info) {
  return "M" + std::to_string(info.param.m) + "_N" + std::to_string(info.param.n) + "_K" + std::to_string(info.param.k);
});

// The pair layout itself: word (p, n) = (X[2p][n], X[2p+1][n]), zeros past K and N.
TEST(Bf16GemmPacking, PairsInterleaveRowPairsAndZeroPad) {
  if (!Supported()) GTEST_SKIP() << "no avx512_bf16 on this CPU";
  const int rows = 3, cols = 2;
  const std::vector<std::uint16_t> x = {1, 2, 3, 4, 5, 6};  // [3, 2]
  std::vector<std::uint16_t> p(PackedSize(rows, cols), 0xffff);
  ASSERT_EQ(p.size(), 2u * 16u * 2u);
  PackPairs(x.data(), rows, cols, cols, p.data());
  EXPECT_EQ(p[0], 1);
  EXPECT_EQ(p[1], 3);
  EXPECT_EQ(p[2], 2);
  EXPECT_EQ(p[3], 4);
  for (int i = 4; i < 32; ++i) EXPECT_EQ(p[static_cast<std::size_t>(i)], 0) << i;
  EXPECT_EQ(p[32], 5);
  EXPECT_EQ(p[33], 0);
  EXPECT_EQ(p[34], 6);
  EXPECT_EQ(p[35], 0);
  for (int i = 36; i < 64; ++i) EXPECT_EQ(p[static_cast<std::size_t>(i)], 0) << i;
  // Transposed: B = Xᵀ [2, 3] read from X [3, 2]: word (0, n) = (X[n][0], X[n][1]).
  std::vector<std::uint16_t> t(PackedSize(cols, rows), 0xffff);
  PackPairsTransposed(x.data(), cols, rows, cols, t.data());
  EXPECT_EQ(t[0], 1);
  EXPECT_EQ(t[1], 2);
  EXPECT_EQ(t[2], 3);
  EXPECT_EQ(t[3], 4);
  EXPECT_EQ(t[4], 5);
  EXPECT_EQ(t[5], 6);
  for (int i = 6; i < 32; ++i) EXPECT_EQ(t[static_cast<std::size_t>(i)], 0) << i;
}

}  // namespace
}  // namespace terrafe::train::bf16_gemm
