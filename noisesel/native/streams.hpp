// The run's random numbers, each a pure function of (seed, stream, agent, step, index).
//
// The generator is Philox4x64-10 (Salmon, Moraes, Dror and Shaw, "Parallel random numbers: as easy as
// 1, 2, 3", SC 2011), the counter-based generator numpy also ships as np.random.Philox
// (tests/test_streams.py holds the two equal).  Its key is (seed, stream) and its counter
// (index, step, agent, 0); one call gives a block of four 64-bit words, so any number of any run can
// be drawn without drawing the ones before it.  Every engine draws here: the Python engine and the
// compiled core through the extension, the plant FMUs in their library.
//
//   uniform   (w >> 11) + 1/2, times 2^-53: a double in (0, 1), never 0 or 1
//   normal    Box-Muller on a block's two pairs of uniforms: four standard normals per block;
//             normal j of (seed, stream, agent, step) is in block j / 4
//   gamma     Marsaglia and Tsang's squeeze (shape >= 1); attempt i of draw j is block (j << 8) | i
//
// The numbers depend on libm's log, cos and sin (one machine's engines agree bit for bit; another
// libm may round the last bit differently).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace noisesel::streams {

// the streams (the key's second word): what the numbers are for
enum Stream : uint64_t {
  kInitial = 0,      // the plants' initial positions (uniform; step 0)
  kMeasurement = 1,  // the sensor noise's Gaussian part
  kProcess = 2,      // the plants' process-noise increments
  kShape = 3,        // the extra draws of a non-Gaussian sensor law (Student-t, outliers)
  kFaults = 4,       // a sensor fault's own draws (the counter's agent word is the fault's index)
};

using Block = std::array<uint64_t, 4>;

namespace detail {
inline void mulhilo(uint64_t a, uint64_t b, uint64_t& hi, uint64_t& lo) {
  const unsigned __int128 prod = static_cast<unsigned __int128>(a) * b;
  hi = static_cast<uint64_t>(prod >> 64);
  lo = static_cast<uint64_t>(prod);
}
constexpr uint64_t kM0 = 0xD2E7470EE14C6C93ULL, kM1 = 0xCA5A826395121157ULL;  // the round multipliers
constexpr uint64_t kW0 = 0x9E3779B97F4A7C15ULL, kW1 = 0xBB67AE8584CAA73BULL;  // the key's Weyl increments
constexpr double kTwoPi = 6.283185307179586;
}  // namespace detail

// Philox4x64 with 10 rounds
inline Block philox(Block ctr, uint64_t k0, uint64_t k1) {
  for (int r = 0; r < 10; ++r) {
    if (r) {
      k0 += detail::kW0;
      k1 += detail::kW1;
    }
    uint64_t hi0, lo0, hi1, lo1;
    detail::mulhilo(detail::kM0, ctr[0], hi0, lo0);
    detail::mulhilo(detail::kM1, ctr[2], hi1, lo1);
    ctr = {hi1 ^ ctr[1] ^ k0, lo1, hi0 ^ ctr[3] ^ k1, lo0};
  }
  return ctr;
}

inline Block block(uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, uint64_t index) {
  return philox({index, step, agent, 0}, seed, stream);
}

inline double uniform(uint64_t w) { return (static_cast<double>(w >> 11) + 0.5) * 0x1.0p-53; }

// Box-Muller: the normal of the pair (a, b) of words, its cosine (second = false) or sine half
inline double box_muller(uint64_t a, uint64_t b, bool second) {
  const double r = std::sqrt(-2.0 * std::log(uniform(a)));
  const double th = detail::kTwoPi * uniform(b);
  return second ? r * std::sin(th) : r * std::cos(th);
}

// normals 0 .. d-1 of (seed, stream, agent, step) into out
inline void normals(uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, int d, double* out) {
  for (int j0 = 0; j0 < d; j0 += 4) {
    const Block w = block(seed, stream, agent, step, uint64_t(j0 / 4));
    for (int s = 0; s < 4 && j0 + s < d; ++s) out[j0 + s] = box_muller(w[size_t(s & 2)], w[size_t((s & 2) + 1)], s & 1);
  }
}

// uniforms 0 .. d-1 of (seed, stream, agent, step): word j % 4 of block j / 4
inline void uniforms(uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, int d, double* out) {
  for (int j0 = 0; j0 < d; j0 += 4) {
    const Block w = block(seed, stream, agent, step, uint64_t(j0 / 4));
    for (int s = 0; s < 4 && j0 + s < d; ++s) out[j0 + s] = uniform(w[size_t(s)]);
  }
}

constexpr int kGammaAttempts = 256;  // attempts of one gamma draw (each accepted with probability > 0.95)

// Gamma(shape, 1), shape >= 1, draw j of (seed, stream, agent, step) (Marsaglia and Tsang 2000):
// attempt i is block (j << 8) | i, x its first pair's normal and u its third word's uniform.
// After kGammaAttempts rejections (probability below 1e-300) it returns the squeeze's centre d.
inline double gamma(double shape, uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, uint64_t j) {
  const double d = shape - 1.0 / 3.0, c = 1.0 / std::sqrt(9.0 * d);
  for (int i = 0; i < kGammaAttempts; ++i) {
    const Block w = block(seed, stream, agent, step, (j << 8) | uint64_t(i));
    const double x = box_muller(w[0], w[1], false);
    double v = 1.0 + c * x;
    if (v <= 0.0) continue;
    v = v * v * v;
    const double u = uniform(w[2]);
    if (std::log(u) < 0.5 * x * x + d - d * v + d * std::log(v)) return d * v;
  }
  return d;
}

// An outlier draw j of (seed, stream, agent, step): block j << 8, (u, its first word's uniform;
// z, the normal of its second pair)
inline void outlier_draw(uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, uint64_t j, double& u,
                         double& z) {
  const Block w = block(seed, stream, agent, step, j << 8);
  u = uniform(w[0]);
  z = box_muller(w[2], w[3], false);
}

}  // namespace noisesel::streams
