#include "inputs.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "streams.hpp"

namespace noisesel {

SensorNoise::SensorNoise(const EngineConfig& cfg, int m) : cfg_(cfg), m_(m) {
  const auto problems = cfg_.input_problems(m);
  if (!problems.empty()) throw ConfigError(problems);
  if (cfg_.noise_std.empty())
    throw ConfigError(std::vector<Problem>{{"noise.std", "the sensor noise needs the noise schedule (noise.phase_start, noise.std)"}});
  n_ = cfg_.n;
  p_ = cfg_.p(m);
  z_.assign(size_t(n_) * size_t(p_), 0.0);
  last_.assign(z_.size(), 0.0);
}

int SensorNoise::phase(long k) const {
  int i = 0;
  while (i + 1 < int(cfg_.noise_phase_start.size()) && cfg_.noise_phase_start[size_t(i) + 1] <= double(k)) ++i;
  return i;
}

void SensorNoise::unit(long k, double* out) const {
  const auto seed = uint64_t(cfg_.simulation_seed), step = uint64_t(k);
  const double nu = cfg_.noise_dof;
  for (int a = 0; a < n_; ++a) {
    const auto id = uint64_t(cfg_.noise_streams[size_t(a)]);
    double* e = out + size_t(a) * size_t(p_);
    streams::normals(seed, streams::kMeasurement, id, step, p_, e);
    if (cfg_.noise_law == NoiseLaw::StudentT) {
      for (int j = 0; j < p_; ++j) {
        const double v = 2.0 * streams::gamma(0.5 * nu, seed, streams::kShape, id, step, uint64_t(j));
        e[j] = e[j] * std::sqrt((nu - 2.0) / v);
      }
    } else if (cfg_.noise_law == NoiseLaw::Outliers) {
      for (int j = 0; j < p_; ++j) {
        double u, big;
        streams::outlier_draw(seed, streams::kShape, id, step, uint64_t(j), u, big);
        if (u < cfg_.noise_fraction) e[j] = cfg_.noise_scale * big;
      }
    }
  }
}

void SensorNoise::sample(long k, double* out) {
  const size_t np = z_.size();
  if (cfg_.noise_law == NoiseLaw::AR1) {
    const double rho = cfg_.noise_rho, gain = std::sqrt(1.0 - rho * rho);
    if (k < last_k_) last_k_ = -1;
    if (k - last_k_ > kMaxReplay)
      throw std::invalid_argument("the ar1 sensor noise replays its recursion to step " + std::to_string(k) +
                                  ", more than " + std::to_string(kMaxReplay) + " steps at once (start at 0, or "
                                  "nearer the last step asked)");
    for (long s = last_k_ + 1; s <= k; ++s) {
      unit(s, z_.data());
      for (size_t i = 0; i < np; ++i) last_[i] = s == 0 ? z_[i] : rho * last_[i] + gain * z_[i];
    }
    last_k_ = k;
    std::copy(last_.begin(), last_.end(), out);
  } else {
    unit(k, out);
  }
  const double* std = &cfg_.noise_std[size_t(phase(k)) * np];
  for (size_t i = 0; i < np; ++i) out[i] = out[i] * std[i];
  const auto seed = uint64_t(cfg_.simulation_seed);
  for (size_t r = 0; r < cfg_.faults_sensor.size() / 8; ++r) {
    const double* f = &cfg_.faults_sensor[8 * r];
    const long k0 = long(f[3]);
    if (k < k0) continue;
    const size_t at = size_t(f[1]) * size_t(p_) + size_t(f[2]);
    if (f[0] == 0.0) {
      out[at] = out[at] + f[4];
    } else if (f[0] == 1.0) {
      out[at] = out[at] + f[4] * (double(k - k0) * cfg_.sensor_period);
    } else {
      double u, big;
      streams::outlier_draw(seed, streams::kFaults, uint64_t(f[6]), uint64_t(k), uint64_t(f[7]), u, big);
      if (u < f[4]) out[at] = f[5] * std[at] * big;
    }
  }
}

ProcessNoise::ProcessNoise(const EngineConfig& cfg, int m) : seed_(uint64_t(cfg.simulation_seed)) {
  auto problems = cfg.input_problems(m);
  if (cfg.noise_streams.size() != size_t(cfg.n))
    problems.push_back({"noise.streams", "the process noise needs one stream index per local agent"});
  if (!problems.empty()) throw ConfigError(problems);
  for (double a : cfg.noise_streams) streams_.push_back(uint64_t(a));
  for (double v : cfg.noise_process) std_.push_back(std::sqrt(v * cfg.sensor_period));
}

void ProcessNoise::sample(long k, double* out) const {
  const size_t L = std_.size();
  for (size_t a = 0; a < streams_.size() && L; ++a) {
    double* w = out + a * L;
    streams::normals(seed_, streams::kProcess, streams_[a], uint64_t(k), int(L), w);
    for (size_t j = 0; j < L; ++j) w[j] = w[j] * std_[j];
  }
}

void sinusoid(const double* offset, const double* amplitude, const double* frequency, const double* phase, int m,
              double t, double* q, double* qd, double* qdd) {
  for (int j = 0; j < m; ++j) {
    const double arg = frequency[j] * t + phase[j];
    const double s = std::sin(arg), c = std::cos(arg), a = amplitude[j], w = frequency[j];
    q[j] = offset[j] + a * s;
    qd[j] = a * w * c;
    qdd[j] = -a * w * w * s;
  }
}

}  // namespace noisesel
