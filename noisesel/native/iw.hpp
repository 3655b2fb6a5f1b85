// The inverse-Wishart noise estimators of section 3.2 on the diagonal (noisesel/model/noise.py InverseWishart,
// kernels.iw_step): eqs. (11)-(12) with a cumulative, windowed or forgetting memory, and the mode (15).
#pragma once

#include <vector>

#include "config.hpp"

namespace noisesel {

// One estimator for n agents of d channels each (R: d = p; V: d = L).
struct IW {
  EstimatorKind memory = EstimatorKind::Cumulative;
  double lam = 0.0;        // forgetting factor
  double p = 1.0, floor_ = 1e-12;
  bool bias_correction = false;
  int N = 1;               // window length
  int n = 0, d = 0;
  double prior_shape = 0.0;
  std::vector<double> prior;                                // (n, d) Diag(Phi0)
  std::vector<double> shape, scale, bias, ring, ring_bias;  // (n) (n,d) (n,d) (N,n,d) (N,n,d): the evolving state
  int head = 0, filled = 0;

  // The settings shared by R and V (EngineConfig's estimator.*) for n agents of d channels, with the
  // prior scale Phi0 (n, d): given, or derived so that the mode (15) starts at `base`
  // (Phi0 = max(base, floor) (eps0 + 1 + p), as _InverseWishartBase.prior_scale_for); then reset().
  void configure(const EngineConfig& c, int n_, int d_, const std::vector<double>& phi0, bool derived) {
    memory = c.estimator_kind;
    lam = c.estimator_forgetting;
    p = c.estimator_p;
    floor_ = c.estimator_floor;
    N = memory == EstimatorKind::Window ? c.estimator_window : 1;
    n = n_;
    d = d_;
    prior_shape = c.estimator_prior_shape;
    prior = phi0;
    if (derived)
      for (double& x : prior) x = (x > floor_ ? x : floor_) * (prior_shape + 1.0 + p);
    reset();
  }

  // the prior: eps = eps0, Phi = Phi0, nothing remembered
  void reset() {
    shape.assign(size_t(n), prior_shape);
    scale = prior;
    bias.assign(size_t(n) * d, 0.0);
    ring.assign(memory == EstimatorKind::Window ? size_t(N) * n * d : 0, 0.0);
    ring_bias = ring;
    head = 0;
    filled = 0;
  }

  // whether a restored state may be indexed with ("" when it may)
  const char* invariant_problem() const {
    if (n == 0) return "";
    if (!(head >= 0 && head < N && filled >= 0 && filled <= N)) return "the inverse-Wishart window position";
    for (double x : shape)
      if (!(x >= 0)) return "the inverse-Wishart shape";
    return "";
  }

  // eqs. (11)-(12) on the diagonal for one sample per agent (kernels.iw_step)
  void step(const double* sample, const double* bias_in) {
    if (memory == EstimatorKind::Cumulative) {
      for (int a = 0; a < n; ++a) {
        shape[a] += 1.0;
        for (int k = 0; k < d; ++k) {
          scale[a * d + k] += sample[a * d + k] * sample[a * d + k];
          bias[a * d + k] += bias_in[a * d + k];
        }
      }
      return;
    }
    if (memory == EstimatorKind::Forgetting) {
      for (int a = 0; a < n; ++a) {
        shape[a] = lam * shape[a] + 1.0;
        for (int k = 0; k < d; ++k) {
          scale[a * d + k] = lam * scale[a * d + k] + sample[a * d + k] * sample[a * d + k];
          bias[a * d + k] = lam * bias[a * d + k] + bias_in[a * d + k];
        }
      }
      return;
    }
    const bool full = filled == N;
    for (int a = 0; a < n; ++a) {
      if (!full) shape[a] += 1.0;
      for (int k = 0; k < d; ++k) {
        const double sq = sample[a * d + k] * sample[a * d + k];
        const size_t slot = (size_t(head) * n + a) * d + k;
        if (full) {
          scale[a * d + k] -= ring[slot];
          bias[a * d + k] -= ring_bias[slot];
        }
        ring[slot] = sq;
        ring_bias[slot] = bias_in[a * d + k];
        scale[a * d + k] += sq;
        bias[a * d + k] += bias_in[a * d + k];
      }
    }
    if (!full) filled += 1;
    head = (head + 1) % N;
    if (head == 0) {  // re-sum once per lap, so that add/subtract rounding cannot drift
      for (int a = 0; a < n; ++a)
        for (int k = 0; k < d; ++k) {
          double s = prior[a * d + k], b = 0.0;
          for (int j = 0; j < N; ++j) {
            s += ring[(size_t(j) * n + a) * d + k];
            b += ring_bias[(size_t(j) * n + a) * d + k];
          }
          scale[a * d + k] = s;
          bias[a * d + k] = b;
        }
    }
  }

  // the evolving state, for save and restore: f(name, vector) or f(name, int)
  template <class F>
  void state_fields(F&& f) {
    f("shape", shape); f("scale", scale); f("bias", bias); f("ring", ring); f("ring_bias", ring_bias);
    f("head", head); f("filled", filled);
  }

  // eq. (15): Diag(Phi) / (eps + 1 + p), floored (InverseWishart.estimate)
  void estimate(double* out) const {
    for (int a = 0; a < n; ++a) {
      const double den = shape[a] + 1.0 + p;
      for (int k = 0; k < d; ++k) {
        const double num = bias_correction ? scale[a * d + k] - bias[a * d + k] : scale[a * d + k];
        const double v = num / den;
        out[a * d + k] = v > floor_ ? v : floor_;
      }
    }
  }
};


}  // namespace noisesel
