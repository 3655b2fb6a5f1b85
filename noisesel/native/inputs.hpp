// The scenario's time-driven inputs: what the plants sense (their sensor and process noise) and what
// the leader plays, from the inputs section of EngineConfig (config.hpp) and the streams of
// streams.hpp.  Each is a function of the step alone, so any engine draws the same numbers for any
// duration and from any starting step: the Python engine and the compiled core through the
// extension (noisesel/sim/streams.py), the plant and leader FMUs in their library.
#pragma once

#include <cstdint>
#include <vector>

#include "config.hpp"

namespace noisesel {

// The readings' errors e_k of the local agents, (n, p): the law's unit noise (noise.distribution)
// times the phase's standard deviation (noise.phase_start, noise.std), then the sensor faults
// (faults.sensor) in their order.
//   gaussian    z, the kMeasurement stream's normals
//   student-t   z sqrt((nu - 2) / V), V = 2 Gamma(nu / 2) from the kShape stream: unit variance
//   outliers    with probability f (a kShape uniform), scale times a kShape normal, else z
//   ar1         a_k = rho a_(k-1) + sqrt(1 - rho^2) z_k, a_0 = z_0 (a recursion: sample(k) replays from
//               the last step asked, or from 0 when k goes back)
//   bias, drift e + offset, e + rate (k - k0) h from the first sample k0 on
//   outliers    (a fault) from k0: with probability f, scale times the std times a normal of the
//               fault's own kFaults stream
class SensorNoise {
 public:
  static constexpr long kMaxReplay = 10000000;  // ar1: the most steps one sample() replays (about 2 s of work)
  SensorNoise(const EngineConfig& cfg, int m);  // throws ConfigError unless the inputs section is complete
  void sample(long k, double* out);            // e_k, (n, p)
  int n() const { return n_; }
  int p() const { return p_; }
  int phase(long k) const;                     // the noise phase of step k

 private:
  void unit(long k, double* out) const;        // the law's unit noise without the ar1 recursion, (n, p)
  EngineConfig cfg_;
  int n_ = 0, p_ = 0, m_ = 0;
  std::vector<double> z_, last_;               // scratch; the ar1 recursion's last value
  long last_k_ = -1;                           // the step of last_ (-1: none)
};

// w_k, the plants' process-noise increments over [t_k, t_k+1], (n, 2m): normals of the kProcess stream
// times sqrt(V h), V = noise.process (nothing is written when it is empty)
class ProcessNoise {
 public:
  ProcessNoise(const EngineConfig& cfg, int m);  // throws ConfigError unless the inputs section is complete
  void sample(long k, double* out) const;       // w_k, (n, 2m)
  bool empty() const { return std_.empty(); }
  int n() const { return int(streams_.size()); }

 private:
  uint64_t seed_ = 0;
  std::vector<uint64_t> streams_;
  std::vector<double> std_;                      // (2m) sqrt(V h)
};

// The sinusoid q0 = offset + amplitude sin(frequency t + phase) and its two derivatives, each (m)
// (noisesel/components/leader.py; the leader FMU's leader.* settings)
void sinusoid(const double* offset, const double* amplitude, const double* frequency, const double* phase, int m,
              double t, double* q, double* qd, double* qdd);

}  // namespace noisesel
