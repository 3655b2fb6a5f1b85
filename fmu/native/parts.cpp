// The plant and leader FMUs (fmu.hpp): the other parts of the scenario as a system (noisesel export-ssp,
// noisesel/fmu/ssp.py), from the same library.  What depends only on time and the seed (the readings'
// errors, the process noise, the leader's reference) the core computes at each step from engine.txt's
// inputs section (noisesel/native/inputs.hpp), as it does for the in-process run: no tables, any duration.
#include <cmath>

#include "inputs.hpp"

#include "fmu.hpp"

namespace nsfmu {

bool Part::is_input(const std::vector<double>* a) const {
  for (const auto& g : inputs)
    if (&arrays.at(g) == a) return true;
  return false;
}

namespace {

// One robot's plant (the core's plant step and its tail, as Engine::run takes them): tau is held over
// [t_k, t_k+1], the process-noise increment w_k is added, and y_k+1 = [q, qd][:p] + e_k+1 is measured.
// e_k and w_k are the core's (inputs.hpp), functions of the step: the plant runs for any duration.
struct Plant : Part {
  noisesel::dyn::Data data;
  noisesel::PlantSettings settings;
  noisesel::Scratch scratch;
  noisesel::EngineConfig cfg;
  noisesel::SensorNoise noise;
  noisesel::ProcessNoise process;
  int m = 0, p = 0;
  double quantum = 0.0;              // the position sensors' resolution (EngineConfig noise.quantum)
  std::vector<double> q0, q, v, e, w;  // e (p) the reading's error, w (2m) the process noise

  Plant(std::shared_ptr<const noisesel::dyn::Model> model, const PartSettings& s, const noisesel::EngineConfig& c)
      : data(model), settings(c.plant_tableau, c.simulation_plant_substeps, c.sensor_period), cfg(c),
        noise(c, model->nv()), process(c, model->nv()) {
    m = model->nv();
    p = cfg.p(m);
    if (cfg.n != 1 || noise.n() != 1) throw std::runtime_error("engine.txt: a plant has one agent (n = 1)");
    quantum = cfg.noise_quantum;
    scratch.resize(m, 2 * m, 4 * m + 1, 1, settings.tab.stages());
    q0 = s.at("q0");
    if (int(q0.size()) != m) throw std::runtime_error(s.file + ": q0 must hold " + std::to_string(m) + " numbers");
    for (double x : q0)
      if (!std::isfinite(x)) throw std::runtime_error(s.file + ": q0 must be finite");
    e.assign(size_t(p), 0.0);
    w.assign(size_t(2 * m), 0.0);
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
    noise.sample(origin + k, e.data());
    noisesel::measure(q.data(), v.data(), e.data(), arrays["y"].data(), m, p, quantum);
  }
  void restart() override {
    q = q0;
    v.assign(size_t(m), 0.0);
    std::fill(arrays["tau"].begin(), arrays["tau"].end(), 0.0);
    show(0);
  }
  std::string step(long k, double t) override {
    const auto& tau = arrays["tau"];
    noisesel::with_size(m, [&](auto M) {
      noisesel::plant_step<decltype(M)::value>(settings, data, scratch, q.data(), v.data(), tau.data(), m);
    });
    if (!process.empty()) {
      process.sample(origin + k, w.data());
      noisesel::add_process_noise(q.data(), v.data(), w.data(), m);
    }
    if (!noisesel::state_finite(q.data(), v.data(), tau.data(), m))
      return "the plant state is not finite at t = " + std::to_string(t + settings.h) + " s";
    show(k + 1);
    return "";
  }
};

// The leader's reference q0, qd0, qdd0 at the communication points: the core's sinusoid (inputs.hpp) of
// engine.txt's leader.* settings at t_k = k h, as the in-process leader plays it.
struct Leader : Part {
  noisesel::EngineConfig cfg;
  int m = 0;
  Leader(const PartSettings& s, const noisesel::EngineConfig& c) : cfg(c) {
    m = int(s.whole("m", 1, 64));
    auto problems = cfg.input_problems(m);
    if (cfg.leader_offset.empty()) problems.push_back({"leader.offset", "the leader FMU needs the leader.* settings"});
    if (!problems.empty()) throw noisesel::ConfigError(problems);
    for (const char* g : {"q", "qd", "qdd"}) arrays[g].assign(size_t(m), 0.0);
    restart();
  }
  void show(long k) {
    noisesel::sinusoid(cfg.leader_offset.data(), cfg.leader_amplitude.data(), cfg.leader_frequency.data(),
                       cfg.leader_phase.data(), m, double(origin + k) * cfg.sensor_period, arrays["q"].data(),
                       arrays["qd"].data(), arrays["qdd"].data());
  }
  void restart() override { show(0); }
  std::string step(long k, double) override {
    show(k + 1);
    return "";
  }
};

}  // namespace

std::unique_ptr<Part> make_plant(std::shared_ptr<const noisesel::dyn::Model> model, const PartSettings& s,
                                 const noisesel::EngineConfig& cfg) {
  cfg.validate(model->nv());
  return std::make_unique<Plant>(std::move(model), s, cfg);
}

std::unique_ptr<Part> make_leader(const PartSettings& s, const noisesel::EngineConfig& cfg) {
  return std::make_unique<Leader>(s, cfg);
}

}  // namespace nsfmu
