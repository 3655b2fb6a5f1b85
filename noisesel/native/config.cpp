// The engine configuration's validator and text form (config.hpp).
#include "config.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <numeric>
#include <set>
#include <sstream>
#include <type_traits>

namespace noisesel {

namespace {

std::string lines_of(const std::vector<Problem>& problems) {
  std::string out;
  for (const auto& p : problems) out += (out.empty() ? "" : "\n") + p.key + ": " + p.message;
  return out;
}

std::string number(double x) {  // every digit a double needs
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

// the sizes the checks below allow: beyond them a run cannot finish or fit (docs/fmu.md, limits)
constexpr int kMaxAgents = 100000;
constexpr int kMaxThreads = 1024;
constexpr int kMaxSubsteps = 10000;
constexpr int kMaxWindow = 1000000;
constexpr int kMaxDelay = 10000;  // as SimulationSettings.message_delay
constexpr int kMaxStages = 16;
constexpr long kMaxEvery = 1000000000L;

}  // namespace

ConfigError::ConfigError(std::vector<Problem> problems)
    : std::invalid_argument(lines_of(problems)), problems_(std::move(problems)) {}

std::string describe(const std::vector<Problem>& problems) { return lines_of(problems); }

UnscentedWeights unscented_weights(int L, double kappa, double mu, double varsigma) {
  // the operations of ukf.unscented_weights, in its order
  UnscentedWeights w;
  const double Ld = double(L);
  w.lambda = std::pow(mu, 2) * (Ld + kappa) - Ld;
  w.spread = std::sqrt(Ld + w.lambda);
  w.weight = 1.0 / (2.0 * (Ld + w.lambda));
  w.central_cov = w.lambda / (Ld + w.lambda) + (1.0 - std::pow(mu, 2) + varsigma);
  return w;
}

long EngineConfig::selection_every() const {
  if (selection_kind == SelectionKind::AllNeighbors) return 1;
  const double r = std::round(selection_period / sensor_period);
  return r >= 1.0 ? long(std::min(r, double(kMaxEvery))) : 1L;
}

std::string odd_ratio_problem(double x, double* out) {
  if (!std::isfinite(x)) return "is not finite";
  for (long q = 1; q <= 99; ++q) {
    const double pr = std::round(x * double(q));
    if (std::fabs(pr / double(q) - x) <= 1e-12) {
      long p = long(pr);
      const long g = std::gcd(p, q);
      p /= g;
      const long qq = q / g;
      if (p % 2 == 0 || qq % 2 == 0)
        return "= " + std::to_string(p) + "/" + std::to_string(qq) + ": p and q must both be odd (eq. 20)";
      if (!(double(p) / double(qq) > 1.0 && double(p) / double(qq) < 2.0))
        return "= " + std::to_string(p) + "/" + std::to_string(qq) + " must lie in (1, 2)";
      if (out) *out = double(p) / double(qq);
      return "";
    }
  }
  return "is not a ratio of small odd integers p/q (q <= 99)";
}

// ------------------------------------------------------------------ validation
namespace {
bool whole_in(double x, double lo, double hi) { return x >= lo && x <= hi && x == std::floor(x); }

}  // namespace

// the scenario's time-driven inputs (inputs.hpp): each empty where a front end does not need it
std::vector<Problem> EngineConfig::input_problems(int m) const {
  const EngineConfig& c = *this;
  std::vector<Problem> out;
  const bool dims = m >= 1 && m <= 64 && n_net >= 1 && n_net <= kMaxAgents && n >= 1 && n <= n_net;
  auto bad = [&](const std::string& key, const std::string& why) { out.push_back({key, why}); };
  auto finite_all = [](const std::vector<double>& v, double lo) {
    return std::all_of(v.begin(), v.end(), [lo](double x) { return std::isfinite(x) && x >= lo; });
  };
  if (!whole_in(c.simulation_seed, 0.0, 9007199254740991.0))
    bad("simulation.seed", "must be a whole number in [0, 2^53), got " + number(c.simulation_seed));
  if (!(std::isfinite(c.noise_dof) && c.noise_dof > 2.0)) bad("noise.distribution.dof", "must be > 2 and finite");
  if (!(c.noise_fraction >= 0.0 && c.noise_fraction <= 1.0)) bad("noise.distribution.fraction", "must lie in [0, 1]");
  if (!(std::isfinite(c.noise_scale) && c.noise_scale > 0.0)) bad("noise.distribution.scale", "must be positive");
  if (!(c.noise_rho > -1.0 && c.noise_rho < 1.0)) bad("noise.distribution.rho", "must lie in (-1, 1)");
  if (!(std::isfinite(sensor_period) && sensor_period > 0)) {
    bad("noise.sensor_period", "must be positive and finite");
    return out;
  }
  if (!dims) {
    bad("n", "the dimensions (n local agents of n_net, m = " + std::to_string(m) + " joints) are out of range");
    return out;
  }
  const size_t na = size_t(c.n), pp = size_t(c.p(m)), L = size_t(2 * m);
  if (!c.noise_std.empty() || !c.noise_phase_start.empty()) {
    const size_t P = c.noise_phase_start.size();
    bool ok = P >= 1 && c.noise_phase_start[0] == 0.0;
    for (size_t i = 0; ok && i < P; ++i)
      ok = whole_in(c.noise_phase_start[i], 0.0, 9e15) && (i == 0 || c.noise_phase_start[i] > c.noise_phase_start[i - 1]);
    if (!ok) bad("noise.phase_start", "must be steps: 0, then increasing whole numbers");
    if (c.noise_std.size() != P * na * pp)
      bad("noise.std", "needs " + std::to_string(P * na * pp) + " values (P, n, p), got " + std::to_string(c.noise_std.size()));
    else if (!finite_all(c.noise_std, 0.0)) bad("noise.std", "must be finite and non-negative");
    if (c.noise_streams.size() != na)
      bad("noise.streams", "needs " + std::to_string(na) + " values (n), got " + std::to_string(c.noise_streams.size()));
  }
  if (!c.noise_streams.empty() && !std::all_of(c.noise_streams.begin(), c.noise_streams.end(),
                                               [](double x) { return whole_in(x, 0.0, 4294967295.0); }))
    bad("noise.streams", "must be agent indices, whole numbers >= 0");
  if (!c.noise_process.empty()) {
    if (c.noise_process.size() != L)
      bad("noise.process", "needs " + std::to_string(L) + " values (L = 2m), got " + std::to_string(c.noise_process.size()));
    else if (!finite_all(c.noise_process, 0.0)) bad("noise.process", "must be finite and non-negative");
  }
  if (c.faults_sensor.size() % 8) bad("faults.sensor", "needs rows of 8 values, got " + std::to_string(c.faults_sensor.size()));
  else
    for (size_t r = 0; r < c.faults_sensor.size() / 8; ++r) {
      const double* f = &c.faults_sensor[8 * r];
      const std::string row = "row " + std::to_string(r) + ": ";
      if (!whole_in(f[0], 0, 2)) bad("faults.sensor", row + "the kind must be 0 (bias), 1 (drift) or 2 (outliers)");
      else if (!whole_in(f[1], 0, double(na) - 1)) bad("faults.sensor", row + "no such local agent");
      else if (!whole_in(f[2], 0, double(m) - 1)) bad("faults.sensor", row + "no such joint");
      else if (!whole_in(f[3], 0, 9e15)) bad("faults.sensor", row + "the first sample must be a whole number >= 0");
      else if (!std::isfinite(f[4]) || (f[0] == 2 && !(f[4] >= 0 && f[4] <= 1)))
        bad("faults.sensor", row + "the value must be finite (a fraction in [0, 1] for outliers)");
      else if (!(std::isfinite(f[5]) && f[5] >= 0)) bad("faults.sensor", row + "the scale must be finite and >= 0");
      else if (!whole_in(f[6], 0, 4294967295.0) || !whole_in(f[7], 0, 1 << 20))
        bad("faults.sensor", row + "the fault's index and the joint's place must be whole numbers >= 0");
    }
  const std::vector<double>* lead[] = {&c.leader_offset, &c.leader_amplitude, &c.leader_frequency, &c.leader_phase};
  const char* lead_keys[] = {"leader.offset", "leader.amplitude", "leader.frequency", "leader.phase"};
  const bool any = std::any_of(std::begin(lead), std::end(lead), [](auto* v) { return !v->empty(); });
  for (int i = 0; any && i < 4; ++i) {
    if (lead[i]->size() != size_t(m))
      bad(lead_keys[i], "needs " + std::to_string(m) + " values (m) when the leader is set, got " +
                            std::to_string(lead[i]->size()));
    else if (!finite_all(*lead[i], -INFINITY)) bad(lead_keys[i], "must be finite");
  }
  return out;
}

std::vector<Problem> EngineConfig::problems(int m) const {
  std::vector<Problem> out;
  auto bad = [&](const std::string& key, const std::string& why) { out.push_back({key, why}); };
  auto finite = [](double x) { return std::isfinite(x); };
  auto all_of = [](const std::vector<double>& v, auto&& pred) { return std::all_of(v.begin(), v.end(), pred); };
  auto sized = [&](const char* key, const std::vector<double>& v, size_t count, const std::string& shape) {
    if (v.size() == count) return true;
    bad(key, "needs " + std::to_string(count) + " values " + shape + ", got " + std::to_string(v.size()));
    return false;
  };
  auto in_range = [&](const char* key, long x, long lo, long hi) {
    if (x >= lo && x <= hi) return true;
    bad(key, "must lie in [" + std::to_string(lo) + ", " + std::to_string(hi) + "], got " + std::to_string(x));
    return false;
  };
  auto tableau = [&](const char* akey, const char* bkey, const Tableau& t) {
    const size_t s = t.b.size();
    if (s < 1 || s > size_t(kMaxStages)) {
      bad(bkey, "needs 1 to " + std::to_string(kMaxStages) + " stages, got " + std::to_string(s));
      return;
    }
    if (!all_of(t.b, finite)) bad(bkey, "must be finite");
    if (!sized(akey, t.a, s * s, "(s, s)")) return;
    for (size_t r = 0; r < s; ++r)
      for (size_t c = 0; c < s; ++c) {
        const double x = t.a[r * s + c];
        if (!std::isfinite(x) || (c >= r && x != 0.0)) {
          bad(akey, "must be finite and strictly lower triangular (an explicit scheme)");
          return;
        }
      }
  };

  if (m < 1 || m > 64) bad("robot", "the compiled core supports 1 to 64 joints, the model has " + std::to_string(m));
  const bool dims = in_range("n_net", n_net, 1, kMaxAgents) && in_range("n", n, 1, n_net);
  in_range("robot.threads", threads, 1, kMaxThreads);
  if (!(finite(sensor_period) && sensor_period > 0)) bad("noise.sensor_period", "must be positive and finite");
  if (!(finite(noise_quantum) && noise_quantum >= 0)) bad("noise.quantum", "must be non-negative and finite");
  const int L = 2 * m, pp = p(m);

  // the filter
  if (!finite(ukf_kappa)) bad("estimator.ukf.kappa", "must be finite");
  if (!(finite(ukf_mu) && ukf_mu > 0)) bad("estimator.ukf.mu", "must be positive and finite");
  if (!finite(ukf_varsigma)) bad("estimator.ukf.varsigma", "must be finite");
  if (finite(ukf_kappa) && finite(ukf_mu) && ukf_mu > 0) {
    const UnscentedWeights w = unscented_weights(L, ukf_kappa, ukf_mu, ukf_varsigma);
    if (!(double(L) + ukf_kappa > 0))
      bad("estimator.ukf.kappa", "L + kappa = " + number(L + ukf_kappa) + " (L = " + std::to_string(L) +
                                     ") must be positive");
    else if (!(double(L) + w.lambda > 0) || !finite(w.weight) || !finite(w.central_cov))
      bad("estimator.ukf.mu", "mu^2 (L + kappa) leaves no spread for the sigma points in double precision");
  }
  tableau("estimator.ukf.a", "estimator.ukf.b", ukf_tableau);
  in_range("estimator.ukf.substeps", ukf_substeps, 1, kMaxSubsteps);
  if (!(finite(ukf_initial_velocity_variance) && ukf_initial_velocity_variance > 0))
    bad("estimator.ukf.initial_velocity_variance", "must be positive and finite");
  if (sized("estimator.process_noise.density", process_noise_density, size_t(L), "(L = 2m)") &&
      !all_of(process_noise_density, [](double x) { return std::isfinite(x) && x >= 0; }))
    bad("estimator.process_noise.density", "must be finite and non-negative");
  if (ukf_measure == Measure::Position &&
      (simulation_transmit == Transmit::Measurement || simulation_self_signal == SelfSignal::Measurement))
    bad("estimator.ukf.measure", "raw velocity measurements do not exist when only positions are measured");

  // the noise estimators
  if (!(finite(estimator_p) && estimator_p > 0)) bad("estimator.p", "must be positive and finite");
  if (!(finite(estimator_prior_shape) && estimator_prior_shape >= 0))
    bad("estimator.prior_shape", "must be non-negative and finite");
  if (!(finite(estimator_floor) && estimator_floor > 0)) bad("estimator.floor", "must be positive and finite");
  if (estimator_kind == EstimatorKind::Window) in_range("estimator.window", estimator_window, 1, kMaxWindow);
  if (estimator_kind == EstimatorKind::Forgetting &&
      !(finite(estimator_forgetting) && estimator_forgetting > 0 && estimator_forgetting < 1))
    bad("estimator.forgetting", "must lie in (0, 1)");
  if (dims) {
    const size_t np = size_t(n) * size_t(pp);
    if (!estimator_prior_scale.empty()) {
      if (sized("estimator.prior_scale", estimator_prior_scale, np, "(n, p)") &&
          !all_of(estimator_prior_scale, [](double x) { return std::isfinite(x) && x > 0; }))
        bad("estimator.prior_scale", "must be positive and finite");
    } else if (sized("estimator.nominal_R", estimator_nominal_R, np, "(n, p), when estimator.prior_scale is empty") &&
               !all_of(estimator_nominal_R, [](double x) { return std::isfinite(x) && x >= 0; })) {
      bad("estimator.nominal_R", "must be finite and non-negative");
    }
  }

  // selection
  if (selection_kind != SelectionKind::AllNeighbors) {
    const double h = sensor_period, ratio = selection_period / h;
    if (!(finite(selection_period) && selection_period > 0) || !finite(ratio) ||
        std::fabs(ratio - std::round(ratio)) > 1e-9 * std::max(1.0, ratio) || std::round(ratio) < 1 ||
        ratio > double(kMaxEvery))
      bad("selection.period", "T_ns = " + number(selection_period) + " s must be a whole multiple of the sensor "
                              "period " + number(h) + " s (at most 1e9 of them)");
  }
  if (selection_kind == SelectionKind::WMSR) {
    if (selection_f < 0 || selection_f > kMaxAgents) bad("selection.f", "F must lie in [0, the number of agents]");
  } else if (selection_f != 0) {
    bad("selection.f", "only selection.kind = w-msr trims values; F must be 0");
  }
  if (selection_kind == SelectionKind::Consistency) {
    if (selection_window < 2 || selection_window > kMaxWindow)
      bad("selection.window", "W must lie in [2, " + std::to_string(kMaxWindow) + "] samples");
    else if (size_t(selection_window) * size_t(std::max(n_net, 1)) * size_t(std::max(m, 1)) > kMaxValues)
      bad("selection.window", "W n_net m must be at most " + std::to_string(kMaxValues) + " remembered values");
    if (!(std::isfinite(selection_high) && selection_high > 0))
      bad("selection.high", "must be finite and positive");
    if (!(std::isfinite(selection_low) && selection_low >= 0 && selection_low <= selection_high))
      bad("selection.low", "must be finite, non-negative and at most selection.high");
  } else if (selection_window != 0 || selection_high != 0.0 || selection_low != 0.0) {
    bad("selection.window", "only selection.kind = consistency has a window and bounds; they must be 0");
  }
  if (selection_kind == SelectionKind::Huber) {
    if (!(std::isfinite(selection_c) && selection_c > 0)) bad("selection.c", "Huber's c must be finite and positive");
  } else if (selection_c != 0.0) {
    bad("selection.c", "only selection.kind = huber has a constant c; it must be 0");
  }
  if (selection_kind == SelectionKind::NoiseThreshold ||
      (selection_kind == SelectionKind::Consistency && !selection_xi.empty())) {
    if (sized("selection.xi", selection_xi, size_t(m), "(m)") &&
        !all_of(selection_xi, [](double x) { return std::isfinite(x) && x >= 0 && x < 1; }))
      bad("selection.xi", "xi must lie in [0, 1): the weight 1 - omega must stay positive below the threshold");
    if (!selection_readmit.empty() && sized("selection.readmit", selection_readmit, size_t(m), "(m), or empty") &&
        selection_xi.size() == size_t(m)) {
      bool ok = true;
      for (size_t kk = 0; kk < size_t(m); ++kk)
        ok = ok && std::isfinite(selection_readmit[kk]) && selection_readmit[kk] >= 0 &&
             selection_readmit[kk] <= selection_xi[kk];
      if (!ok) bad("selection.readmit", "must lie in [0, xi] per joint");
    }
  } else if (!selection_readmit.empty()) {
    bad("selection.readmit", "hysteresis needs selection.kind = noise-threshold");
  } else if (!selection_xi.empty() && selection_xi.size() != size_t(m)) {
    sized("selection.xi", selection_xi, size_t(m), "(m)");
  }

  // the controller
  if (dims) {
    if (sized("controller.alpha", controller_alpha, size_t(n), "(n)"))
      for (double a : controller_alpha) {
        const std::string why = odd_ratio_problem(a, nullptr);
        if (!why.empty()) {
          bad("controller.alpha", "alpha = " + number(a) + " " + why);
          break;
        }
      }
    for (auto [key, v] : {std::make_pair("controller.beta", &controller_beta),
                          std::make_pair("controller.kappa", &controller_kappa)})
      if (sized(key, *v, size_t(n), "(n)") && !all_of(*v, [](double x) { return std::isfinite(x) && x > 0; }))
        bad(key, "must be positive and finite");
  }
  if (!(finite(controller_bae_scale) && controller_bae_scale >= 0))
    bad("controller.bae_scale", "must be non-negative and finite");
  if (!(finite(controller_boundary_layer) && controller_boundary_layer >= 0))
    bad("controller.boundary_layer", "must be non-negative and finite");

  // timing and the plant
  in_range("simulation.message_delay", simulation_message_delay, 0, kMaxDelay);
  tableau("plant.a", "plant.b", plant_tableau);
  in_range("simulation.plant_substeps", simulation_plant_substeps, 1, kMaxSubsteps);

  // the graph
  if (dims) {
    if (sized("graph.leader", graph_leader, size_t(n), "(n)") &&
        !all_of(graph_leader, [](double x) { return std::isfinite(x) && x >= 0; }))
      bad("graph.leader", "must be finite and non-negative");
    const size_t S = graph_times.size();
    if (S < 1 || S > 100000) {
      bad("graph.times", "needs 1 to 100000 phases, got " + std::to_string(S));
    } else {
      bool ok = graph_times[0] == 0.0;
      for (size_t s = 1; s < S; ++s) ok = ok && std::isfinite(graph_times[s]) && graph_times[s] > graph_times[s - 1];
      if (!ok) bad("graph.times", "must start at 0 and increase");
      const double total = double(S) * double(n) * double(n_net);
      if (total > double(kMaxValues)) bad("graph.adjacency", "(S, n, n_net) is too large");
      else if (sized("graph.adjacency", graph_adjacency, S * size_t(n) * size_t(n_net), "(S, n, n_net)") &&
               !all_of(graph_adjacency, [](double x) { return std::isfinite(x) && x >= 0; }))
        bad("graph.adjacency", "must be finite and non-negative");
    }
  }
  // faults: each empty or (n, m); the lie's three together
  if (dims) {
    const size_t nm = size_t(n) * size_t(m);
    auto starts = [&](const char* key, const std::vector<double>& v) {
      if (!v.empty() && sized(key, v, nm, "(n, m), or empty") &&
          !all_of(v, [](double x) { return x == -1.0 || (x >= 0 && x <= 9e15 && x == std::floor(x)); }))
        bad(key, "must be -1 (none) or a step, a whole number >= 0");
    };
    if (!faults_agents.empty() && sized("faults.agents", faults_agents, size_t(n), "(n), or empty") &&
        !all_of(faults_agents, [](double x) { return x == 0.0 || x == 1.0; }))
      bad("faults.agents", "must be 0 or 1");
    starts("faults.stuck_start", faults_stuck_start);
    starts("faults.lie_start", faults_lie_start);
    const bool lie = !faults_lie_start.empty();
    if (lie != !faults_lie_noise_level.empty() || lie != !faults_lie_fixed.empty())
      bad("faults.lie_start", "faults.lie_start, lie_noise_level and lie_fixed are all (n, m) or all empty");
    else if (lie) {
      if (sized("faults.lie_noise_level", faults_lie_noise_level, nm, "(n, m)") &&
          !all_of(faults_lie_noise_level, [](double x) { return std::isfinite(x) && x >= 0; }))
        bad("faults.lie_noise_level", "must be finite and non-negative");
      if (sized("faults.lie_fixed", faults_lie_fixed, nm, "(n, m)") &&
          !all_of(faults_lie_fixed, [](double x) { return x == 0.0 || x == 1.0; }))
        bad("faults.lie_fixed", "must be 0 or 1");
    }
  }
  for (auto& pr : input_problems(m)) out.push_back(std::move(pr));
  return out;
}

void EngineConfig::validate(int m) const {
  auto problems_ = problems(m);
  if (!problems_.empty()) throw ConfigError(std::move(problems_));
}

// ------------------------------------------------------------------ text form
namespace {

struct Writer {
  std::ostringstream out;
  void line(const char* key, const std::string& values) { out << key << (values.empty() ? "" : " ") << values << "\n"; }
  void operator()(const char* key, const int& x, const char*) { line(key, std::to_string(x)); }
  void operator()(const char* key, const double& x, const char*) { line(key, number(x)); }
  void operator()(const char* key, const bool& x, const char*) { line(key, x ? "true" : "false"); }
  void operator()(const char* key, const std::vector<double>& v, const char*) {
    std::string s;
    for (size_t i = 0; i < v.size(); ++i) s += (i ? " " : "") + number(v[i]);
    line(key, s);
  }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, const E& e, const char*) { line(key, name_of(e)); }
};

// The values of one line, parsed into the field's type; "" or why not.
struct Reader {
  const std::map<std::string, std::vector<std::string>>* tokens = nullptr;
  std::set<std::string> seen;
  std::vector<Problem>* problems = nullptr;
  std::string what;

  const std::vector<std::string>* find(const char* key) {
    auto it = tokens->find(key);
    if (it == tokens->end()) {
      problems->push_back({key, what + " has no entry for it"});
      return nullptr;
    }
    seen.insert(key);
    return &it->second;
  }
  bool one(const char* key, const std::vector<std::string>& v) {
    if (v.size() == 1) return true;
    problems->push_back({key, what + " must hold one value for it, holds " + std::to_string(v.size())});
    return false;
  }
  static bool to_double(const std::string& tok, double& x) {
    char* end = nullptr;
    x = std::strtod(tok.c_str(), &end);
    return end != tok.c_str() && *end == '\0';
  }
  void operator()(const char* key, int& x, const char*) {
    const auto* v = find(key);
    if (!v || !one(key, *v)) return;
    double d = 0;
    if (!to_double((*v)[0], d) || d != std::floor(d) || !(std::fabs(d) <= 2e9))
      problems->push_back({key, "'" + (*v)[0] + "' is not an integer"});
    else
      x = int(d);
  }
  void operator()(const char* key, double& x, const char*) {
    const auto* v = find(key);
    if (!v || !one(key, *v)) return;
    if (!to_double((*v)[0], x)) problems->push_back({key, "'" + (*v)[0] + "' is not a number"});
  }
  void operator()(const char* key, bool& x, const char*) {
    const auto* v = find(key);
    if (!v || !one(key, *v)) return;
    if ((*v)[0] == "true") x = true;
    else if ((*v)[0] == "false") x = false;
    else problems->push_back({key, "'" + (*v)[0] + "' is not true or false"});
  }
  void operator()(const char* key, std::vector<double>& out, const char*) {
    const auto* v = find(key);
    if (!v) return;
    out.assign(v->size(), 0.0);
    for (size_t i = 0; i < v->size(); ++i)
      if (!to_double((*v)[i], out[i])) {
        problems->push_back({key, "'" + (*v)[i] + "' is not a number"});
        return;
      }
  }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, E& e, const char*) {
    const auto* v = find(key);
    if (!v || !one(key, *v)) return;
    if (!parse_enum((*v)[0], e)) {
      std::string names;
      for (const char* nm : EnumNames<E>::names) names += std::string(names.empty() ? "" : ", ") + nm;
      problems->push_back({key, "'" + (*v)[0] + "' is not one of " + names});
    }
  }
};

}  // namespace

std::string to_text(const EngineConfig& cfg) {
  Writer w;
  EngineConfig::visit(cfg, w);
  return w.out.str();
}

std::vector<Problem> from_text(const std::string& text, EngineConfig& cfg, const std::string& what) {
  std::vector<Problem> problems;
  if (text.size() > kMaxTextBytes) {
    problems.push_back({what, "is larger than " + std::to_string(kMaxTextBytes >> 20) + " MiB"});
    return problems;
  }
  std::map<std::string, std::vector<std::string>> tokens;
  std::istringstream in(text);
  std::string line;
  size_t lineno = 0, values = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key, tok;
    ls >> key;
    if (key.empty()) continue;
    std::vector<std::string> v;
    while (ls >> tok) {
      if (++values > kMaxValues) {
        problems.push_back({what, "holds more than " + std::to_string(kMaxValues) + " values"});
        return problems;
      }
      v.push_back(tok);
    }
    if (!tokens.emplace(key, std::move(v)).second)
      problems.push_back({key, what + ":" + std::to_string(lineno) + " repeats it"});
  }
  Reader r;
  r.tokens = &tokens;
  r.problems = &problems;
  r.what = what;
  EngineConfig::visit(cfg, r);
  for (const auto& kv : tokens)
    if (!r.seen.count(kv.first)) problems.push_back({kv.first, what + " names a key the engine does not have"});
  return problems;
}

std::string EngineConfig::set_value(const std::string& key, int index, double value) {
  std::string why = "is not a setting of the engine";
  visit(*this, [&](const char* k, auto& field, const char*) {
    if (key != k) return;
    using T = std::decay_t<decltype(field)>;
    if constexpr (std::is_same_v<T, double>) {
      field = value;
      why.clear();
    } else if constexpr (std::is_same_v<T, int>) {
      if (value != std::floor(value) || !(std::fabs(value) <= 2e9)) why = "must be a whole number";
      else { field = int(value); why.clear(); }
    } else if constexpr (std::is_same_v<T, std::vector<double>>) {
      if (index < 0 || size_t(index) >= field.size()) why = "has no entry " + std::to_string(index + 1);
      else { field[size_t(index)] = value; why.clear(); }
    } else {
      why = "is a choice, not a number";
    }
  });
  return why;
}

}  // namespace noisesel
