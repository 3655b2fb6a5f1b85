// The true plants (noisesel/model/plant.py Plant.step, Scenario._run's measure): one robot's forward
// dynamics over a sensor period with the torque held, its process noise, and its noisy measurement.
// The simulation's engine and the plant FMU both step a plant with these functions.
#pragma once

#include <cmath>
#include <vector>

#include "config.hpp"
#include "dynamics.hpp"
#include "ukf.hpp"

namespace noisesel {

struct PlantSettings {
  Tableau tab;
  int substeps = 1;
  double h = 1e-3;
  PlantSettings() = default;
  PlantSettings(const Tableau& t, int substeps_, double h_) : tab(t), substeps(substeps_), h(h_) {}
};

// q, v (m) over [t, t + h] with tau (m) held: the tableau's Runge-Kutta steps of (qd, ABA(q, qd, tau))
template <int M>
void plant_step(const PlantSettings& s, dyn::Data& d, Scratch& sc, double* q, double* v, const double* tau, int m);

// the process-noise increment w (2m: q's then qd's) added to the state (Scenario._run)
inline void add_process_noise(double* q, double* v, const double* w, int m) {
  for (int kk = 0; kk < m; ++kk) {
    q[kk] = q[kk] + w[kk];
    v[kk] = v[kk] + w[m + kk];
  }
}

// whether q, v, tau of `count` entries are all finite, as the Python engine tests it (their sum)
inline bool state_finite(const double* q, const double* v, const double* tau, int count) {
  double chk = 0.0;
  for (int i = 0; i < count; ++i) chk += q[i] + v[i] + tau[i];
  return std::isfinite(chk);
}

// y = [q, qd][:p] + z (Scenario._run.measure): z (p) the scaled measurement noise; with quantum > 0 each
// position is rounded to the nearest multiple of it (ties to even, as numpy's rint)
inline void measure(const double* q, const double* v, const double* z, double* y, int m, int p, double quantum) {
  for (int i = 0; i < p; ++i) {
    const double x = i < m ? q[i] : v[i - m];
    y[i] = x + z[i];
    if (quantum > 0.0 && i < m) y[i] = std::nearbyint(y[i] / quantum) * quantum;
  }
}

extern template void plant_step<0>(const PlantSettings&, dyn::Data&, Scratch&, double*, double*, const double*, int);
extern template void plant_step<3>(const PlantSettings&, dyn::Data&, Scratch&, double*, double*, const double*, int);
extern template void plant_step<6>(const PlantSettings&, dyn::Data&, Scratch&, double*, double*, const double*, int);

}  // namespace noisesel
