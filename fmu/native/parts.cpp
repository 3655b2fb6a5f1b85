// The plant and leader FMUs (fmu.hpp): the other parts of the scenario as a system (noisesel export-ssp,
// noisesel/fmu/ssp.py), from the same library.  Everything that depends only on time and the seed was
// computed at export, as the in-process run computes it, and ships in resources/*.f64 (little-endian
// float64, C order).
#include <cmath>

#include "fmu.hpp"

namespace nsfmu {

bool Part::is_input(const std::vector<double>* a) const {
  for (const auto& g : inputs)
    if (&arrays.at(g) == a) return true;
  return false;
}

namespace {

// One robot's plant (the core's plant step and its tail, as Engine::run takes them): tau is held over
// [t_k, t_k+1], the process-noise increment w_k is added, and y_k+1 = [q, qd][:p] + z_k+1 is measured.
struct Plant : Part {
  noisesel::dyn::Data data;
  noisesel::PlantSettings settings;
  noisesel::Scratch scratch;
  int m = 0, p = 0;
  bool process = false;
  double quantum = 0.0;                 // the position sensors' resolution (EngineConfig noise.quantum)
  std::vector<double> q0, q, v, z, w;  // z (K+1, p) the scaled measurement noise, w (K, 2m) or empty

  Plant(std::shared_ptr<const noisesel::dyn::Model> model, const PartSettings& s, const noisesel::EngineConfig& cfg,
        const std::string& resources)
      : data(model), settings(cfg.plant_tableau, cfg.simulation_plant_substeps, cfg.sensor_period) {
    m = model->nv();
    p = cfg.p(m);
    quantum = cfg.noise_quantum;
    rows = s.whole("rows", 1, 1000000000L);
    scratch.resize(m, 2 * m, 4 * m + 1, 1, settings.tab.stages());
    q0 = s.at("q0");
    if (int(q0.size()) != m) throw std::runtime_error(s.file + ": q0 must hold " + std::to_string(m) + " numbers");
    for (double x : q0)
      if (!std::isfinite(x)) throw std::runtime_error(s.file + ": q0 must be finite");
    process = s.whole("process", 0, 1) > 0;
    z = read_table(resources + "/measurement_noise.f64", size_t(rows) * size_t(p));
    if (process) w = read_table(resources + "/process_noise.f64", size_t(rows - 1) * 2 * size_t(m));
    arrays["tau"].assign(size_t(m), 0.0);
    arrays["q"].assign(size_t(m), 0.0);
    arrays["qd"].assign(size_t(m), 0.0);
    arrays["y"].assign(size_t(p), 0.0);
    inputs = {"tau"};
    restart();
  }
  void show(long k) {  // the outputs at point k from the state
    auto& qo = arrays["q"];
    auto& qdo = arrays["qd"];
    std::copy(q.begin(), q.end(), qo.begin());
    std::copy(v.begin(), v.end(), qdo.begin());
    noisesel::measure(q.data(), v.data(), &z[size_t(k) * size_t(p)], arrays["y"].data(), m, p, quantum);
  }
  void restart() override {
    q = q0;
    v.assign(size_t(m), 0.0);
    std::fill(arrays["tau"].begin(), arrays["tau"].end(), 0.0);
    show(0);
  }
  std::string step(long k, double t) override {
    if (k + 1 >= rows)
      return "the plant's noise tables end at t = " + std::to_string(t) + " s (simulation.duration at export)";
    const auto& tau = arrays["tau"];
    noisesel::with_size(m, [&](auto M) {
      noisesel::plant_step<decltype(M)::value>(settings, data, scratch, q.data(), v.data(), tau.data(), m);
    });
    if (process) noisesel::add_process_noise(q.data(), v.data(), &w[size_t(k) * 2 * size_t(m)], m);
    if (!noisesel::state_finite(q.data(), v.data(), tau.data(), m))
      return "the plant state is not finite at t = " + std::to_string(t + settings.h) + " s";
    show(k + 1);
    return "";
  }
};

// The leader's reference q0, qd0, qdd0 at the communication points (the config's leader, tabulated).
struct Leader : Part {
  int m = 0;
  std::vector<double> table;  // (K+1, 3, m)
  Leader(const PartSettings& s, const std::string& resources) {
    m = int(s.whole("m", 1, 64));
    rows = s.whole("rows", 1, 1000000000L);
    table = read_table(resources + "/leader.f64", size_t(rows) * 3 * size_t(m));
    for (const char* g : {"q", "qd", "qdd"}) arrays[g].assign(size_t(m), 0.0);
    restart();
  }
  void show(long k) {
    const char* groups[] = {"q", "qd", "qdd"};
    for (size_t s = 0; s < 3; ++s)
      for (int i = 0; i < m; ++i) arrays[groups[s]][size_t(i)] = table[(size_t(k) * 3 + s) * size_t(m) + size_t(i)];
  }
  void restart() override { show(0); }
  std::string step(long k, double t) override {
    if (k + 1 >= rows)
      return "the leader's table ends at t = " + std::to_string(t) + " s (simulation.duration at export)";
    show(k + 1);
    return "";
  }
};

}  // namespace

std::unique_ptr<Part> make_plant(std::shared_ptr<const noisesel::dyn::Model> model, const PartSettings& s,
                                 const noisesel::EngineConfig& cfg, const std::string& resources) {
  cfg.validate(model->nv());
  return std::make_unique<Plant>(std::move(model), s, cfg, resources);
}

std::unique_ptr<Part> make_leader(const PartSettings& s, const std::string& resources) {
  return std::make_unique<Leader>(s, resources);
}

}  // namespace nsfmu
