// noisesel's native FMUs: FMI 2.0 co-simulation over the compiled core.  One library serves three
// kinds of FMU; the resources folder says which (follower.txt, plant.txt or leader.txt).
//
// A follower instance is one follower's controller: its CD-UKF, its inverse-Wishart noise estimators,
// its neighbour selection and its NTSM law, exactly as noisesel/native/engine.hpp runs them in a
// simulation (an Engine with one local agent in a network of n_net).  This file adds no numerics:
// it maps FMI calls onto the engine's steps, with the timing of the pythonfmu slave
// (fmu/noisesel_follower.py, docs/fmu.md):
//
//   set y[*]                  -> message.* and estimate.* reflect the update with y_k (observe)
//   set leader.*, neighbor*.* -> tau[*] and neighbor*.selection[*] reflect the law at t_k (act)
//   fmi2DoStep(t_k, h)        -> commits the point: the filter is at t_k+1 with tau_k held
//
// Exported without feedthrough (io.feedthrough 0, for a generic master: noisesel export-ssp), the
// outputs are only those the last fmi2DoStep computed: doStep(t_k) updates with y_k, acts on the
// inputs set then, and publishes that message and torque.  Only before the first step is the message
// computed on request (the filter's start at y_0).
//
// A plant instance integrates one robot's forward dynamics (the core's plant step) and measures it;
// a leader instance plays the leader's reference from a table (see Part below).
//
// The resources folder holds what noisesel export-fmu / export-ssp wrote (noisesel/fmu_native.py,
// noisesel/ssp.py):
//   model.txt     Pinocchio's text serialization of the reduced robot model (not for the leader)
//   follower.txt  the agent's resolved settings, its variables and tunable parameters
//   plant.txt, leader.txt and their *.f64 tables, for the other two kinds
//
// There is no global mutable state: every instance owns its engine, so instances of one FMU, or of
// FMUs of different robots, may live in one process and be stepped from different threads.

#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "engine.hpp"
#include "fmi2Functions.h"

namespace {

using noisesel::Engine;

constexpr char kMagic[8] = {'n', 's', 'e', 'l', 'F', 'M', 'U', 's'};
constexpr uint32_t kStateVersion = 1;  // bump when the fields of Instance::state_fields change
constexpr int kSettingsFormat = 1;     // follower.txt's "format" line

// ------------------------------------------------------------------ follower.txt
// One entry per line: a key and its numbers ("key v1 v2 ..."), or
//   var <vr> <group> <offset> <name>        an input or output
//   param <vr> <integer> <start> <name>     a tunable parameter
// '#' starts a comment line.
struct Settings {
  std::string file = "follower.txt";  // for messages
  std::map<std::string, std::vector<double>> values;
  std::string guid;
  struct Var { unsigned vr; std::string group; int offset; std::string name; };
  struct Param { unsigned vr; bool integer; double start; std::string name; };
  std::vector<Var> vars;
  std::vector<Param> params;

  const std::vector<double>& at(const std::string& key) const {
    auto it = values.find(key);
    if (it == values.end()) throw std::runtime_error(file + " has no entry '" + key + "'");
    return it->second;
  }
  bool has(const std::string& key) const { return values.count(key) > 0; }
  double num(const std::string& key) const {
    const auto& v = at(key);
    if (v.size() != 1) throw std::runtime_error(file + " entry '" + key + "' must hold one number");
    return v[0];
  }
  std::vector<double>& mut(const std::string& key) {
    auto it = values.find(key);
    if (it == values.end()) throw std::runtime_error(file + " has no entry '" + key + "'");
    return it->second;
  }
};

Settings read_settings(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  Settings s;
  s.file = path.substr(path.find_last_of('/') + 1);
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string key;
    ls >> key;
    const std::string where = path + ":" + std::to_string(lineno);
    if (key == "guid") {
      ls >> s.guid;
    } else if (key == "var") {
      Settings::Var v;
      if (!(ls >> v.vr >> v.group >> v.offset >> v.name)) throw std::runtime_error(where + ": a malformed var line");
      s.vars.push_back(v);
    } else if (key == "param") {
      Settings::Param p;
      int integer = 0;
      if (!(ls >> p.vr >> integer >> p.start >> p.name)) throw std::runtime_error(where + ": a malformed param line");
      p.integer = integer != 0;
      s.params.push_back(p);
    } else {
      std::vector<double> v;
      std::string tok;
      while (ls >> tok) {
        char* end = nullptr;
        const double x = std::strtod(tok.c_str(), &end);
        if (end == tok.c_str() || *end != '\0') throw std::runtime_error(where + ": '" + tok + "' is not a number");
        v.push_back(x);
      }
      s.values[key] = v;
    }
  }
  if (s.num("format") != kSettingsFormat)
    throw std::runtime_error(path + " has settings format " + std::to_string(s.num("format")) + ", this FMU reads " +
                             std::to_string(kSettingsFormat));
  return s;
}

std::vector<std::vector<double>> tableau_rows(const Settings& s, const std::string& prefix, int stages) {
  std::vector<std::vector<double>> a;
  for (int r = 0; r < stages; ++r) a.push_back(s.at(prefix + ".a" + std::to_string(r)));
  return a;
}

// ------------------------------------------------------------------ tunable parameters
// The built-in kinds' tunable fields (Component.fmu_parameters), and how each one changes the
// engine's settings: the C++ twin of their native_spec.  noisesel export-fmu asks this table
// (noisesel_fmu_tunable) before it declares a parameter, so a field missing here is an export
// error, never a parameter without effect.
std::string odd_ratio_problem(double x, double* out) {
  if (!std::isfinite(x)) return "is not finite";
  for (long q = 1; q <= 99; ++q) {
    const double pr = std::round(x * double(q));
    if (std::fabs(pr / double(q) - x) <= 1e-12) {
      long p = long(pr), g = std::gcd(p, q);
      p /= g;
      const long qq = q / g;
      if (p % 2 == 0 || qq % 2 == 0)
        return "= " + std::to_string(p) + "/" + std::to_string(qq) + ": p and q must both be odd (eq. 20)";
      if (!(double(p) / double(qq) > 1.0 && double(p) / double(qq) < 2.0))
        return "= " + std::to_string(p) + "/" + std::to_string(qq) + " must lie in (1, 2)";
      *out = double(p) / double(qq);
      return "";
    }
  }
  return "is not a ratio of small odd integers p/q (q <= 99)";
}

// Apply parameter `name` (= value v, component k for per-joint ones) to settings s; "" or the problem.
std::string apply_parameter(Settings& s, const std::string& name, int k, double v) {
  auto set = [&](const char* key, double x) { s.mut(key)[0] = x; };
  auto both = [&](const std::string& field, double x) {  // the R and V estimators share the field
    set(("R." + field).c_str(), x);
    if (s.num("V.present") > 0) set(("V." + field).c_str(), x);
  };
  auto finite = [&]() { return std::isfinite(v); };
  if (name == "estimator.p") {
    if (!(finite() && v > 0)) return "must be positive";
    both("p", v);
  } else if (name == "estimator.prior_shape") {
    if (!(finite() && v >= 0)) return "must be non-negative";
    both("prior_shape", v);
  } else if (name == "estimator.window") {
    if (!(v >= 1 && v == std::floor(v) && v <= 1e6)) return "must be a positive integer, at most 1e6";
    both("window", v);
  } else if (name == "estimator.forgetting") {
    if (!(finite() && v > 0 && v < 1)) return "must lie in (0, 1)";
    both("lam", v);
  } else if (name == "estimator.ukf.kappa" || name == "estimator.ukf.mu" || name == "estimator.ukf.varsigma") {
    if (!finite()) return "is not finite";
    if (name == "estimator.ukf.mu" && !(v > 0)) return "must be positive";
    set(name == "estimator.ukf.kappa" ? "ukf.kappa" : name == "estimator.ukf.mu" ? "ukf.mu" : "ukf.varsigma", v);
  } else if (name == "selection.xi") {
    if (!(finite() && v >= 0 && v < 1)) return "must lie in [0, 1)";
    auto& xi = s.mut("sel.xi");
    if (k < 0 || k >= int(xi.size())) return "has no joint " + std::to_string(k + 1);
    xi[k] = v;
  } else if (name == "selection.period") {
    const double h = s.num("h"), ratio = v / h;
    if (!(finite() && v > 0) || std::fabs(ratio - std::round(ratio)) > 1e-9 * std::max(1.0, ratio) ||
        std::round(ratio) < 1 || ratio > 1e9)
      return "must be a whole multiple of the sensor period (at most 1e9 of them)";
    set("sel.every", std::round(ratio));
  } else if (name == "controller.alpha") {
    double a = 0.0;
    const std::string why = odd_ratio_problem(v, &a);
    if (!why.empty()) return "alpha " + why;
    set("ctl.alpha", a);
  } else if (name == "controller.beta" || name == "controller.kappa") {
    if (!(finite() && v > 0)) return "must be positive";
    set(name == "controller.beta" ? "ctl.beta" : "ctl.kappa", v);
  } else if (name == "controller.bae_scale" || name == "controller.boundary_layer") {
    if (!(finite() && v >= 0)) return "must be non-negative";
    set(name == "controller.bae_scale" ? "ctl.bae_scale" : "ctl.phi", v);
  } else if (name == "graph.leader") {
    if (!(finite() && v >= 0)) return "must be non-negative";
    set("b", v);
  } else {
    return "is not a parameter this FMU knows";
  }
  return "";
}

const char* const kTunables[] = {"estimator.p", "estimator.prior_shape", "estimator.window",
                                 "estimator.forgetting", "estimator.ukf.kappa", "estimator.ukf.mu",
                                 "estimator.ukf.varsigma", "selection.xi", "selection.period",
                                 "controller.alpha", "controller.beta", "controller.kappa",
                                 "controller.bae_scale", "controller.boundary_layer", "graph.leader"};

// The engine of one follower from its settings (what noisesel/native/engine.py build_engine does).
std::unique_ptr<Engine> make_engine(const pinocchio::Model& model, const Settings& s) {
  const int m = model.nv, p = int(s.num("p")), n_net = int(s.num("n_net"));
  auto e = std::make_unique<Engine>(model, 1, p, 1, n_net);
  e->shared_q = s.num("shared_q") > 0;
  e->sqrt_form = s.has("ukf.form") && s.num("ukf.form") > 0;
  // eqs. (5)-(6): the spread c and the weights (ukf.unscented_weights)
  const double L = 2.0 * m, kap = s.num("ukf.kappa"), mu = s.num("ukf.mu"), vs = s.num("ukf.varsigma");
  const double lam = std::pow(mu, 2) * (L + kap) - L;
  if (!(L + lam > 0)) throw std::invalid_argument("L + lambda must be positive (estimator.ukf.mu, estimator.ukf.kappa)");
  e->c = std::sqrt(L + lam);
  e->w = 1.0 / (2.0 * (L + lam));
  e->wc0 = lam / (L + lam) + (1.0 - std::pow(mu, 2) + vs);
  e->stages = int(s.num("ukf.stages"));
  e->a_tab = tableau_rows(s, "ukf", e->stages);
  e->b_tab = s.at("ukf.b");
  e->substeps = int(s.num("ukf.substeps"));
  e->h = s.num("h");
  e->ivv = s.num("ivv");
  e->V0 = s.at("V0");
  for (int which = 0; which < 2; ++which) {
    const std::string pre = which ? "V." : "R.";
    if (which && s.num("V.present") <= 0) continue;
    noisesel::IW& iw = which ? e->iwV : e->iwR;
    iw.memory = int(s.num(pre + "memory"));
    iw.lam = s.num(pre + "lam");
    iw.p = s.num(pre + "p");
    iw.floor_ = s.num(pre + "floor");
    iw.bias_correction = s.num(pre + "bias_correction") > 0;
    iw.N = std::max(1, int(s.num(pre + "window")));
    iw.n = 1;
    iw.prior = s.at(pre + "prior");
    if (s.num(pre + "prior_derived") > 0) {  // Phi0 = max(R0, floor) (eps0 + 1 + p) (prior_scale_for)
      const auto& base = s.at(pre + "prior_base");
      const double shape = s.num(pre + "prior_shape");
      for (size_t i = 0; i < iw.prior.size(); ++i) iw.prior[i] = base[i] * (shape + 1.0 + iw.p);
    }
    iw.d = int(iw.prior.size());
    iw.scale = iw.prior;
    iw.shape.assign(1, s.num(pre + "prior_shape"));
    iw.bias.assign(iw.d, 0.0);
    iw.ring.assign(iw.memory == 1 ? size_t(iw.N) * iw.d : 0, 0.0);
    iw.ring_bias = iw.ring;
    iw.head = 0;
    iw.filled = 0;
    if (which) e->estimate_V = true;
  }
  e->sel_kind = int(s.num("sel.kind"));
  e->sel_every = int(s.num("sel.every"));
  e->xi = s.at("sel.xi");
  e->alpha = {s.num("ctl.alpha")};
  e->beta = {s.num("ctl.beta")};
  e->kappa = {s.num("ctl.kappa")};
  e->bae_mode = int(s.num("ctl.bae_mode"));
  e->bae_scale = s.num("ctl.bae_scale");
  e->phi = s.num("ctl.phi");
  e->fallback_all = s.num("ctl.fallback_all") > 0;
  e->ff_gain = s.num("ctl.ff_gain");
  e->transmit_q_meas = s.num("sig.transmit_q_meas") > 0;
  e->transmit_qd_meas = s.num("sig.transmit_qd_meas") > 0;
  e->self_meas = s.num("sig.self_meas") > 0;
  e->b_lead = {s.num("b")};
  return e;
}

// ------------------------------------------------------------------ saved states
// A saved state: the instance's fields, by name, as doubles (integers are exact up to 2^53).
struct SavedState {
  std::string guid;
  std::vector<std::pair<std::string, std::vector<double>>> fields;
};

// The engine's evolving state, copied out and back (a point's "before" snapshot).
struct Snapshot {
  std::vector<std::vector<double>> parts;
  void take(Engine& e) {
    parts.clear();
    e.state_fields([&](const char*, auto& x) { parts.push_back(as_doubles(x)); });
  }
  void give(Engine& e) const {
    size_t i = 0;
    e.state_fields([&](const char*, auto& x) { from_doubles(parts.at(i++), x); });
  }
  static std::vector<double> as_doubles(const std::vector<double>& x) { return x; }
  static std::vector<double> as_doubles(long x) { return {double(x)}; }
  static std::vector<double> as_doubles(int x) { return {double(x)}; }
  static void from_doubles(const std::vector<double>& v, std::vector<double>& x) { x = v; }
  static void from_doubles(const std::vector<double>& v, long& x) { x = long(std::clamp(v.at(0), -9e15, 9e15)); }
  static void from_doubles(const std::vector<double>& v, int& x) { x = int(std::clamp(v.at(0), -2e9, 2e9)); }
};

// ------------------------------------------------------------------ the plant and leader FMUs
// The other parts of the scenario as a system (noisesel export-ssp, noisesel/ssp.py): the same
// library, told by its resources which FMU it is (plant.txt or leader.txt instead of follower.txt).
// A part keeps its variables in named arrays (the `group` of its var lines); everything that depends
// only on time and the seed was computed at export, as the in-process run computes it, and ships in
// resources/*.f64 (little-endian float64, C order).  Their outputs at t_k are the values at t_k; no
// output depends on an input at the same point, so a generic master's one-step exchange is exact.
std::vector<double> read_table(const std::string& path, size_t count) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::vector<double> v(count);
  in.read(reinterpret_cast<char*>(v.data()), std::streamsize(count * sizeof(double)));
  if (size_t(in.gcount()) != count * sizeof(double) || in.peek() != std::char_traits<char>::eof())
    throw std::runtime_error(path + " does not hold the " + std::to_string(count) + " numbers its settings announce");
  return v;
}

struct Part {
  std::map<std::string, std::vector<double>> arrays;  // by group: inputs and outputs
  std::vector<std::string> inputs;                    // the groups that are inputs
  long rows = 0;                                      // communication points in the tables
  virtual ~Part() = default;
  virtual void restart() = 0;                   // the state at t0 (instantiate, reset)
  virtual std::string step(long k, double t) = 0;  // from point k to k + 1: "" or why not
  bool is_input(const std::vector<double>* a) const {
    for (const auto& g : inputs)
      if (&arrays.at(g) == a) return true;
    return false;
  }
};

// One robot's plant (Scenario._run's plant step, with the core's plant_agent): tau is held over
// [t_k, t_k+1], the process-noise increment w_k is added, and y_k+1 = [q, qd][:p] + z_k+1 is measured.
struct Plant : Part {
  std::unique_ptr<Engine> eng;  // one agent; only its plant (plant_agent) is used
  int m = 0, p = 0;
  bool process = false;
  std::vector<double> q0, z, w;  // z (K+1, p) the scaled measurement noise, w (K, 2m) or empty
  Plant(const pinocchio::Model& model, const Settings& s, const std::string& resources) {
    m = model.nv;
    p = int(s.num("p"));
    rows = long(s.num("rows"));
    eng = std::make_unique<Engine>(model, 1, p, 1, 1);
    eng->h = s.num("h");
    eng->p_stages = int(s.num("plant.stages"));
    eng->pa_tab = tableau_rows(s, "plant", eng->p_stages);
    eng->pb_tab = s.at("plant.b");
    eng->p_substeps = int(s.num("plant.substeps"));
    q0 = s.at("q0");
    if (int(q0.size()) != m) throw std::runtime_error("plant.txt: q0 must hold " + std::to_string(m) + " numbers");
    process = s.num("process") > 0;
    z = read_table(resources + "/measurement_noise.f64", size_t(rows) * p);
    if (process) w = read_table(resources + "/process_noise.f64", size_t(rows - 1) * 2 * m);
    arrays["tau"].assign(m, 0.0);
    arrays["q"].assign(m, 0.0);
    arrays["qd"].assign(m, 0.0);
    arrays["y"].assign(p, 0.0);
    inputs = {"tau"};
    restart();
  }
  void measure(long k) {  // the outputs at point k from the state
    auto& q = arrays["q"];
    auto& qd = arrays["qd"];
    auto& y = arrays["y"];
    for (int i = 0; i < m; ++i) { q[i] = eng->q[i]; qd[i] = eng->v[i]; }
    for (int i = 0; i < p; ++i) {
      const double x = i < m ? eng->q[i] : eng->v[i - m];
      y[i] = x + z[size_t(k) * p + i];
    }
  }
  void restart() override {
    std::copy(q0.begin(), q0.end(), eng->q.begin());
    std::fill(eng->v.begin(), eng->v.end(), 0.0);
    std::fill(arrays["tau"].begin(), arrays["tau"].end(), 0.0);
    measure(0);
  }
  std::string step(long k, double t) override {
    if (k + 1 >= rows)
      return "the plant's noise tables end at t = " + std::to_string(t) + " s (simulation.duration at export)";
    const auto& tau = arrays["tau"];
    std::copy(tau.begin(), tau.end(), eng->tau.begin());
    eng->plant_agent(0);
    if (process)
      for (int i = 0; i < m; ++i) {
        eng->q[i] = eng->q[i] + w[size_t(k) * 2 * m + i];
        eng->v[i] = eng->v[i] + w[size_t(k) * 2 * m + m + i];
      }
    double chk = 0.0;
    for (int i = 0; i < m; ++i) chk += eng->q[i] + eng->v[i] + tau[i];
    if (!std::isfinite(chk)) return "the plant state is not finite at t = " + std::to_string(t + eng->h) + " s";
    measure(k + 1);
    return "";
  }
};

// The leader's reference q0, qd0, qdd0 at the communication points (the config's leader, tabulated).
struct Leader : Part {
  int m = 0;
  std::vector<double> table;  // (K+1, 3, m)
  Leader(const Settings& s, const std::string& resources) {
    m = int(s.num("m"));
    rows = long(s.num("rows"));
    table = read_table(resources + "/leader.f64", size_t(rows) * 3 * m);
    for (const char* g : {"q", "qd", "qdd"}) arrays[g].assign(m, 0.0);
    restart();
  }
  void show(long k) {
    const char* groups[] = {"q", "qd", "qdd"};
    for (int s = 0; s < 3; ++s)
      for (int i = 0; i < m; ++i) arrays[groups[s]][i] = table[(size_t(k) * 3 + s) * m + i];
  }
  void restart() override { show(0); }
  std::string step(long k, double t) override {
    if (k + 1 >= rows)
      return "the leader's table ends at t = " + std::to_string(t) + " s (simulation.duration at export)";
    show(k + 1);
    return "";
  }
};

enum class Mode { Instantiated, Initialization, Stepping, Terminated, Failed };

// ------------------------------------------------------------------ one instance
struct Instance {
  std::string name;
  fmi2CallbackFunctions cb{};
  bool logging = false;
  pinocchio::Model model;
  Settings exported;       // as exported (reset returns here)
  Settings settings;       // with the parameters applied
  std::unique_ptr<Engine> eng;
  std::unique_ptr<Part> part;  // a plant or leader FMU (then the follower's members are unused)
  bool feedthrough = true;     // the follower's outputs follow its inputs at the current point (docs/fmu.md)
  Mode mode = Mode::Instantiated;
  std::string failure;     // why the instance refuses to step (Mode::Failed)

  int m = 0, p = 0, n_net = 0, agent = 0;  // agent is 1-based
  double h = 0.0, t0 = 0.0;
  long k = 0;                               // communication points committed since the start
  std::vector<int> neighbors;               // 1-based
  std::vector<double> graph_times, graph_rows;  // (S,), (S, n_net): this agent's row of each phase
  std::vector<std::vector<int>> graph_cols;     // per phase, the agents it hears (0-based)
  std::vector<int> heard;                       // the agents it hears in any phase (0-based)
  // variables: inputs, outputs, parameters
  std::vector<double> y, lead, nbr, tau, msg, est, sel, par;
  std::map<unsigned, std::pair<std::vector<double>*, int>> reals;  // vr -> (array, offset)
  std::map<unsigned, int> param_of;                                 // vr -> parameter index
  std::vector<std::string> var_name;                                // by vr, for messages
  // the current point: what is computed, and the engine before it
  bool observed = false, acted = false;      // outputs valid for the current inputs
  bool obs_taken = false, act_taken = false; // the snapshots below are of this point
  Snapshot before_observe, before_act;
  // work arrays of act
  std::vector<double> ib_q, ib_qd, ib_qdd, ib_nl, acc;

  // The message is passed as the format itself, with every '%' doubled and no variadic
  // arguments: correct for loggers that format (as the standard says) and for those that do not.
  void log(fmi2Status st, const std::string& msg_) const {
    if (!cb.logger || !(logging || st != fmi2OK)) return;
    std::string fmt;
    fmt.reserve(msg_.size());
    for (char ch : msg_) {
      fmt += ch;
      if (ch == '%') fmt += '%';
    }
    cb.logger(cb.componentEnvironment, name.c_str(), st,
              st == fmi2OK ? "logAll" : st == fmi2Warning ? "logStatusWarning" : "logStatusError", fmt.c_str());
  }
  fmi2Status fail(const std::string& why) {  // refuse to step until reset
    failure = why;
    mode = Mode::Failed;
    log(fmi2Error, why);
    return fmi2Error;
  }

  static bool exists(const std::string& path) { return std::ifstream(path).good(); }

  void load(const std::string& resources) {
    if (exists(resources + "/leader.txt")) {  // no robot model: a table
      exported = read_settings(resources + "/leader.txt");
      part = std::make_unique<Leader>(exported, resources);
      return load_part();
    }
    std::ifstream mf(resources + "/model.txt");
    if (!mf) throw std::runtime_error("cannot read " + resources + "/model.txt");
    std::stringstream buf;
    buf << mf.rdbuf();
    model.loadFromString(buf.str());
    if (exists(resources + "/plant.txt")) {
      exported = read_settings(resources + "/plant.txt");
      if (int(exported.num("m")) != model.nv) throw std::runtime_error("model.txt and plant.txt disagree on the joints");
      part = std::make_unique<Plant>(model, exported, resources);
      return load_part();
    }
    exported = read_settings(resources + "/follower.txt");
    feedthrough = !exported.has("io.feedthrough") || exported.num("io.feedthrough") > 0;
    m = model.nv;
    if (int(exported.num("m")) != m) throw std::runtime_error("model.txt and follower.txt disagree on the joints");
    p = int(exported.num("p"));
    n_net = int(exported.num("n_net"));
    agent = int(exported.num("agent"));
    h = exported.num("h");
    for (double j : exported.at("neighbors")) neighbors.push_back(int(j));
    graph_times = exported.at("graph.times");
    for (size_t s = 0; s < graph_times.size(); ++s) {
      const auto& row = exported.at("graph.row" + std::to_string(s));
      if (int(row.size()) != n_net) throw std::runtime_error("follower.txt: graph.row" + std::to_string(s));
      graph_rows.insert(graph_rows.end(), row.begin(), row.end());
      graph_cols.emplace_back();
      for (int j = 0; j < n_net; ++j)
        if (row[j] != 0.0) graph_cols.back().push_back(j);
    }
    for (int j = 0; j < n_net; ++j)
      for (const auto& c : graph_cols)
        if (std::find(c.begin(), c.end(), j) != c.end()) {
          heard.push_back(j);
          break;
        }
    const int nb = int(neighbors.size()), S = 4;  // message signals: q, qd, qdd_hat, noise_level
    y.assign(p, 0.0); lead.assign(3 * m, 0.0); nbr.assign(size_t(nb) * S * m, 0.0); tau.assign(m, 0.0);
    msg.assign(S * m, 0.0); est.assign(2 * m, 0.0); sel.assign(size_t(nb) * m, 1.0);
    ib_q.assign(n_net * m, 0.0); ib_qd = ib_q; ib_qdd = ib_q; ib_nl = ib_q; acc.assign(m, 0.0);
    std::map<std::string, std::vector<double>*> groups = {{"y", &y}, {"leader", &lead}, {"nbr", &nbr},
                                                          {"tau", &tau}, {"msg", &msg}, {"est", &est},
                                                          {"sel", &sel}};
    for (const auto& v : exported.vars) {
      auto g = groups.find(v.group);
      if (g == groups.end() || v.offset < 0 || v.offset >= int(g->second->size()))
        throw std::runtime_error("follower.txt: variable " + std::to_string(v.vr) + " of group " + v.group +
                                 " is out of range");
      reals[v.vr] = {g->second, v.offset};
    }
    par.clear();
    for (size_t i = 0; i < exported.params.size(); ++i) {
      par.push_back(exported.params[i].start);
      param_of[exported.params[i].vr] = int(i);
    }
    settings = exported;
  }

  void load_part() {
    h = exported.num("h");
    for (const auto& v : exported.vars) {
      auto g = part->arrays.find(v.group);
      if (g == part->arrays.end() || v.offset < 0 || v.offset >= int(g->second.size()))
        throw std::runtime_error(exported.file + ": variable " + std::to_string(v.vr) + " of group " + v.group +
                                 " is out of range");
      reals[v.vr] = {&g->second, v.offset};
    }
    settings = exported;
  }

  bool is_input(const std::vector<double>* arr) const {
    return part ? part->is_input(arr) : arr == &y || arr == &lead || arr == &nbr;
  }

  // a plant or leader over one communication step of `steps` sensor periods
  fmi2Status step_part(long steps) {
    for (long i = 0; i < steps; ++i) {
      const std::string why = part->step(k, now());
      if (!why.empty()) return fail(why);
      k += 1;
    }
    return fmi2OK;
  }

  std::string vr_name(unsigned vr) const {
    for (const auto& pr : exported.params)
      if (pr.vr == vr) return pr.name;
    for (const auto& v : exported.vars)
      if (v.vr == vr) return v.name;
    return "value reference " + std::to_string(vr);
  }

  // exitInitializationMode: the parameters into the settings, then the engine
  fmi2Status configure() {
    if (part) {
      k = 0;
      mode = Mode::Stepping;
      return fmi2OK;
    }
    settings = exported;
    for (size_t i = 0; i < exported.params.size(); ++i) {
      const auto& pr = exported.params[i];
      if (par[i] == pr.start) continue;  // the exported settings already hold the start values
      std::string base = pr.name;
      int joint = -1;
      const auto br = base.find('[');
      if (br != std::string::npos) {
        joint = std::atoi(base.c_str() + br + 1) - 1;
        base = base.substr(0, br);
      }
      const std::string why = apply_parameter(settings, base, joint, par[i]);
      if (!why.empty()) return fail("parameter " + pr.name + " = " + std::to_string(par[i]) + " " + why);
    }
    try {
      eng = make_engine(model, settings);
    } catch (const std::exception& ex) {
      return fail(std::string("the parameters do not make a controller: ") + ex.what());
    }
    k = 0;
    observed = acted = obs_taken = act_taken = false;
    before_observe.parts.clear();
    before_act.parts.clear();
    mode = Mode::Stepping;
    return fmi2OK;
  }

  // Without feedthrough, message.* and estimate.* are calculated in initialization mode (the filter's
  // start at the y set then, with the parameters set then): a provisional engine, which
  // exitInitializationMode builds again.
  bool initial_observe() {
    if (configure() != fmi2OK) return false;
    mode = Mode::Initialization;
    return observe();
  }

  double now() const { return t0 + double(k) * h; }

  int phase(double t) const {  // graph.Graph.phase: the last switching time <= t
    int s = 0;
    for (size_t i = 0; i < graph_times.size(); ++i)
      if (graph_times[i] <= t) s = int(i);
    return s;
  }

  void report_events() {
    for (const auto& ev : eng->events)
      if (ev.kind == 0)
        log(fmi2Warning, "follower " + std::to_string(agent) + ": filter covariance lost positive-definiteness at t=" +
                             std::to_string(ev.t) + " s (smallest eigenvalue " + std::to_string(ev.value) +
                             "); repaired by eigenvalue flooring");
    eng->events.clear();
  }

  // the update with y_k, and the message (FollowerController.observe + message)
  bool observe() {
    if (obs_taken) before_observe.give(*eng);  // y was set again: redo the point from its start
    else before_observe.take(*eng);
    obs_taken = true;
    acted = act_taken = false;
    for (int i = 0; i < p; ++i)
      if (!std::isfinite(y[i])) { fail("input y[" + std::to_string(i + 1) + "] is not finite"); return false; }
    if (k == 0) {
      eng->start_filters(y.data());
    } else {
      std::copy(y.begin(), y.end(), eng->y.begin());
      const int status = eng->observe(now());
      if (status) {
        report_events();
        fail("follower " + std::to_string(agent) + ": " +
             (status == 2 ? "innovation covariance is singular" : "filter prior covariance is not finite") +
             " at t=" + std::to_string(now()) + " s");
        return false;
      }
    }
    report_events();
    const auto& e = *eng;
    for (int kk = 0; kk < m; ++kk) {
      msg[kk] = e.transmit_q_meas ? e.y[kk] : e.mean[kk];
      msg[m + kk] = e.transmit_qd_meas ? e.y[m + kk] : e.mean[m + kk];
      msg[2 * m + kk] = e.qdd_hat[kk];
      msg[3 * m + kk] = e.R[kk];
      est[kk] = e.mean[kk];
      est[m + kk] = e.mean[m + kk];
    }
    observed = true;
    return true;
  }

  // selection, law, torque and the filter's prediction to t_k+1 (FollowerController.act)
  bool act() {
    if (!observed && !observe()) return false;
    if (act_taken) before_act.give(*eng);  // an input changed: redo the control step
    else before_act.take(*eng);
    act_taken = true;
    for (size_t i = 0; i < lead.size(); ++i)
      if (!std::isfinite(lead[i])) { fail("input " + lead_name(int(i)) + " is not finite"); return false; }
    for (size_t i = 0; i < nbr.size(); ++i)
      if (!std::isfinite(nbr[i])) { fail("input " + nbr_name(int(i)) + " is not finite"); return false; }
    const int me = agent - 1;
    std::fill(ib_q.begin(), ib_q.end(), 0.0); std::fill(ib_qd.begin(), ib_qd.end(), 0.0);
    std::fill(ib_qdd.begin(), ib_qdd.end(), 0.0); std::fill(ib_nl.begin(), ib_nl.end(), 0.0);
    auto put = [&](int j, const double* src) {  // a message (4 signals x m) into inbox row j
      for (int kk = 0; kk < m; ++kk) {
        ib_q[j * m + kk] = src[kk];
        ib_qd[j * m + kk] = src[m + kk];
        ib_qdd[j * m + kk] = src[2 * m + kk];
        ib_nl[j * m + kk] = src[3 * m + kk];
      }
    };
    put(me, msg.data());
    for (size_t r = 0; r < neighbors.size(); ++r) put(neighbors[r] - 1, &nbr[r * 4 * m]);
    Engine& e = *eng;
    const double t = now();
    const int ph = phase(t);
    const double* Arow = &graph_rows[size_t(ph) * n_net];
    if (k % e.sel_every == 0) e.reselect(0, ib_nl.data(), m, heard.data(), int(heard.size()));
    const double* sq = e.self_meas ? e.y.data() : e.mean.data();
    const double* sqd = e.self_meas ? e.y.data() + m : e.mean.data() + m;
    e.law(0, Arow, graph_cols[ph].data(), int(graph_cols[ph].size()), ib_q.data(), ib_qd.data(), ib_qdd.data(), sq,
          sqd, e.b_lead[0], lead.data(), acc.data());
    e.torque(0, sq, sqd, acc.data());
    const bool ok = e.predict_agent(0, t);
    report_events();
    if (!ok) {
      fail("follower " + std::to_string(agent) + ": filter covariance is not finite at t=" + std::to_string(t) + " s");
      return false;
    }
    for (int kk = 0; kk < m; ++kk) tau[kk] = e.tau[kk];
    for (size_t r = 0; r < neighbors.size(); ++r)
      for (int kk = 0; kk < m; ++kk) sel[r * m + kk] = e.omega[size_t(neighbors[r] - 1) * m + kk];
    acted = true;
    return true;
  }

  std::string lead_name(int i) const {
    static const char* f[] = {"q", "qd", "qdd"};
    return std::string("leader.") + f[i / m] + "[" + std::to_string(i % m + 1) + "]";
  }
  std::string nbr_name(int i) const {
    static const char* f[] = {"q", "qd", "qdd_hat", "noise_level"};
    const int r = i / (4 * m), sg = (i / m) % 4;
    return "neighbor" + std::to_string(neighbors[r]) + "." + f[sg] + "[" + std::to_string(i % m + 1) + "]";
  }

  // everything that evolves, for fmi2GetFMUstate / fmi2SetFMUstate: f(name, vector<double>&)
  template <class F>
  void state_fields(F&& f) {
    std::vector<double> scal = {double(k), t0, double(observed), double(acted), double(obs_taken),
                                double(act_taken)};
    f("instance", scal);
    f("parameters", par);
    f("y", y); f("leader", lead); f("neighbors", nbr); f("tau", tau); f("message", msg); f("estimate", est);
    f("selection", sel);
    eng->state_fields([&](const char* nm, auto& x) { f(std::string("engine.") + nm, x); });
    for (size_t i = 0; i < before_observe.parts.size(); ++i) f("before_observe." + std::to_string(i), before_observe.parts[i]);
    for (size_t i = 0; i < before_act.parts.size(); ++i) f("before_act." + std::to_string(i), before_act.parts[i]);
    k = long(scal[0]); t0 = scal[1]; observed = scal[2] > 0; acted = scal[3] > 0; obs_taken = scal[4] > 0;
    act_taken = scal[5] > 0;
  }

  SavedState save() {
    SavedState st;
    st.guid = exported.guid;
    if (before_observe.parts.empty()) before_observe.take(*eng);
    if (before_act.parts.empty()) before_act.take(*eng);
    state_fields([&](const std::string& nm, auto& x) { st.fields.emplace_back(nm, Snapshot::as_doubles(x)); });
    return st;
  }

  fmi2Status restore(const SavedState& st) {
    if (st.guid != exported.guid) return error("the state belongs to another FMU (GUID " + st.guid + ")");
    auto field = [&](const std::string& nm) -> const std::vector<double>* {
      for (const auto& pr : st.fields)
        if (pr.first == nm) return &pr.second;
      return nullptr;
    };
    const auto* pars = field("parameters");
    if (!pars || pars->size() != par.size()) return error("the state's parameters do not fit this FMU");
    for (const auto& pr : st.fields)
      for (double x : pr.second)
        if (!std::isfinite(x)) return error("the state is corrupted: field " + pr.first + " is not finite");
    // the parameters first: they decide the shapes (the window length) of everything else
    std::vector<double> keep = par;
    par = *pars;
    if (configure() != fmi2OK) { par = keep; return fmi2Error; }
    before_observe.take(*eng);
    before_act.take(*eng);
    std::string bad;
    state_fields([&](const std::string& nm, auto& x) {
      const auto* v = field(nm);
      const auto cur = Snapshot::as_doubles(x);
      if (!v || v->size() != cur.size()) { if (bad.empty()) bad = nm; return; }
      Snapshot::from_doubles(*v, x);
    });
    if (!bad.empty()) return fail("the state does not fit this FMU: field " + bad);
    const std::string why = invariant_problem();
    if (!why.empty()) return fail("the state is corrupted: " + why);
    mode = Mode::Stepping;
    return fmi2OK;
  }

  // what a restored state must satisfy before the engine may index with it ("" when it does)
  std::string invariant_problem() const {
    auto whole = [](double x, double lo, double hi) { return x == std::floor(x) && x >= lo && x <= hi; };
    if (!whole(double(k), 0, 9e15)) return "the step count";
    for (const noisesel::IW* iw : {&eng->iwR, &eng->iwV}) {
      if (iw->n == 0) continue;
      if (!(iw->head >= 0 && iw->head < iw->N && iw->filled >= 0 && iw->filled <= iw->N))
        return "the inverse-Wishart window position";
      for (double x : iw->shape)
        if (!(x >= 0)) return "the inverse-Wishart shape";
    }
    if (!whole(double(eng->k), 0, 9e15)) return "the engine's step count";
    return "";
  }

  fmi2Status error(const std::string& why) {  // an error that leaves the instance as it was
    log(fmi2Error, why);
    return fmi2Error;
  }
};

// ------------------------------------------------------------------ serialized states
void put_bytes(std::vector<char>& out, const void* p, size_t n) {
  const char* c = static_cast<const char*>(p);
  out.insert(out.end(), c, c + n);
}

// FNV-1a over the payload: a corrupted buffer is refused before any value is read
uint64_t checksum(const char* p, size_t n) {
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i < n; ++i) {
    h ^= uint8_t(p[i]);
    h *= 1099511628211ull;
  }
  return h;
}

std::vector<char> serialize(const SavedState& st) {
  std::vector<char> out;
  put_bytes(out, kMagic, sizeof kMagic);
  put_bytes(out, &kStateVersion, sizeof kStateVersion);
  auto put_str = [&](const std::string& s) {
    const uint32_t n = uint32_t(s.size());
    put_bytes(out, &n, sizeof n);
    put_bytes(out, s.data(), n);
  };
  put_str(st.guid);
  const uint32_t nf = uint32_t(st.fields.size());
  put_bytes(out, &nf, sizeof nf);
  for (const auto& f : st.fields) {
    put_str(f.first);
    const uint64_t cnt = f.second.size();
    put_bytes(out, &cnt, sizeof cnt);
    put_bytes(out, f.second.data(), cnt * sizeof(double));
  }
  // trailer: the payload's checksum, then the total length (catches truncation and padding)
  const uint64_t sum = checksum(out.data(), out.size());
  put_bytes(out, &sum, sizeof sum);
  const uint64_t total = out.size() + sizeof(uint64_t);
  put_bytes(out, &total, sizeof total);
  return out;
}

// "" and the state, or why the buffer is not a state of this format.  Every read is checked
// against the end of the payload (before the trailer); nothing is allocated from an unchecked count.
std::string deserialize(const char* buf, size_t size, SavedState& st) {
  constexpr size_t kHead = sizeof kMagic + sizeof(uint32_t), kTrail = 2 * sizeof(uint64_t);
  if (size < kHead + kTrail || std::memcmp(buf, kMagic, sizeof kMagic) != 0)
    return "the buffer is not a serialized noisesel FMU state";
  uint32_t version = 0;
  std::memcpy(&version, buf + sizeof kMagic, sizeof version);
  if (version != kStateVersion)
    return "the serialized state has version " + std::to_string(version) + "; this FMU reads version " +
           std::to_string(kStateVersion);
  uint64_t total = 0, sum = 0;
  std::memcpy(&total, buf + size - sizeof total, sizeof total);
  if (total != size) return "the serialized state is truncated or padded (" + std::to_string(size) + " bytes, " +
                            "its trailer says " + std::to_string(total) + ")";
  const size_t end = size - kTrail;
  std::memcpy(&sum, buf + end, sizeof sum);
  if (sum != checksum(buf, end)) return "the serialized state is corrupted (checksum mismatch)";
  size_t pos = kHead;
  auto take = [&](void* dst, size_t n) {
    if (pos > end || n > end - pos) return false;
    std::memcpy(dst, buf + pos, n);
    pos += n;
    return true;
  };
  auto take_str = [&](std::string& s) {
    uint32_t n = 0;
    if (!take(&n, sizeof n) || n > 4096 || n > end - pos) return false;
    s.assign(buf + pos, n);
    pos += n;
    return true;
  };
  if (!take_str(st.guid)) return "the serialized state is corrupted (its GUID)";
  uint32_t nf = 0;
  if (!take(&nf, sizeof nf) || nf > 4096) return "the serialized state is corrupted (its field count)";
  for (uint32_t i = 0; i < nf; ++i) {
    std::string name;
    uint64_t cnt = 0;
    if (!take_str(name) || !take(&cnt, sizeof cnt) || cnt > (end - pos) / sizeof(double))
      return "the serialized state is corrupted (field " + std::to_string(i + 1) + ")";
    std::vector<double> v(static_cast<size_t>(cnt));
    if (!take(v.data(), size_t(cnt) * sizeof(double)))
      return "the serialized state is corrupted (field " + name + ")";
    st.fields.emplace_back(std::move(name), std::move(v));
  }
  if (pos != end) return "the serialized state is corrupted (trailing bytes)";
  return "";
}

std::string precise(double x) {  // every digit a double needs
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

std::string path_from_uri(const char* uri) {
  std::string s = uri ? uri : "";
  if (s.rfind("file://", 0) == 0) s = s.substr(7);
  else if (s.rfind("file:", 0) == 0) s = s.substr(5);
  if (s.rfind("localhost/", 0) == 0) s = s.substr(9);
  std::string out;  // percent-decoding
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      out += char(std::strtol(s.substr(i + 1, 2).c_str(), nullptr, 16));
      i += 2;
    } else {
      out += s[i];
    }
  }
  while (out.size() > 1 && out.back() == '/') out.pop_back();
  return out;
}

Instance* as_instance(fmi2Component c) { return static_cast<Instance*>(c); }

// No C++ exception crosses the C API: whatever escapes an entry point (a bad allocation, an
// out-of-range access in a corrupted state) fails the instance with a log line, fmi2Error.
fmi2Status guard_failure(fmi2Component c, const char* where) {
  std::string why = "an unexpected error";
  try {
    throw;
  } catch (const std::exception& ex) {
    why = ex.what();
  } catch (...) {
  }
  if (c) {
    try {
      as_instance(c)->fail(std::string(where) + " failed: " + why);
    } catch (...) {
    }
  }
  return fmi2Error;
}

fmi2Status unsupported(fmi2Component c, const char* what) {
  if (c) as_instance(c)->log(fmi2Error, std::string(what) + " is not supported by this co-simulation FMU");
  return fmi2Error;
}

}  // namespace

// ====================================================================== FMI 2.0 entry points
extern "C" {

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

// a non-FMI query for noisesel export-fmu: 1 if this library applies the tunable parameter `name`
FMI2_Export int noisesel_fmu_tunable(const char* name) {
  for (const char* t : kTunables)
    if (std::strcmp(t, name) == 0) return 1;
  return 0;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t, const fmi2String[]) {
  try {
    if (!c) return fmi2Error;
    as_instance(c)->logging = on != fmi2False;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetDebugLogging");
  }
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean, fmi2Boolean loggingOn) {
  try {
    auto inst = std::make_unique<Instance>();
    inst->name = instanceName ? instanceName : "";
    if (functions) inst->cb = *functions;
    inst->logging = loggingOn != fmi2False;
    if (fmuType != fmi2CoSimulation) {
      inst->log(fmi2Error, "this FMU supports co-simulation only");
      return nullptr;
    }
    try {
      inst->load(path_from_uri(fmuResourceLocation));
    } catch (const std::exception& ex) {
      inst->log(fmi2Error, std::string("cannot load the FMU's resources: ") + ex.what());
      return nullptr;
    }
    if (fmuGUID && inst->exported.guid != fmuGUID) {
      inst->log(fmi2Error, "GUID mismatch: the model description says " + std::string(fmuGUID) +
                               ", the resources were exported as " + inst->exported.guid);
      return nullptr;
    }
    return inst.release();
  } catch (...) {
    return nullptr;
  }
}

void fmi2FreeInstance(fmi2Component c) {
  try { delete as_instance(c);
  } catch (...) {
    return;
  }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean, fmi2Real, fmi2Real startTime, fmi2Boolean, fmi2Real) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->mode != Mode::Instantiated) return s->error("fmi2SetupExperiment is allowed only after fmi2Instantiate");
    if (!std::isfinite(startTime)) return s->error("fmi2SetupExperiment: the start time is not finite");
    if (s->part && startTime != 0.0)
      return s->error("fmi2SetupExperiment: this FMU's tables start at t = 0, not " + std::to_string(startTime));
    s->t0 = startTime;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetupExperiment");
  }
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->mode != Mode::Instantiated) return s->error("fmi2EnterInitializationMode is allowed only once, after "
                                                       "fmi2Instantiate or fmi2Reset");
    s->mode = Mode::Initialization;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2EnterInitializationMode");
  }
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->mode != Mode::Initialization) return s->error("fmi2ExitInitializationMode outside initialization mode");
    return s->configure();
  } catch (...) {
    return guard_failure(c, "fmi2ExitInitializationMode");
  }
}

fmi2Status fmi2Terminate(fmi2Component c) {
  try {
    if (!c) return fmi2Error;
    as_instance(c)->mode = Mode::Terminated;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2Terminate");
  }
}

fmi2Status fmi2Reset(fmi2Component c) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    s->mode = Mode::Instantiated;
    s->failure.clear();
    s->eng.reset();
    s->k = 0;
    s->t0 = 0.0;
    s->observed = s->acted = s->obs_taken = s->act_taken = false;
    s->before_observe.parts.clear();
    s->before_act.parts.clear();
    if (s->part) s->part->restart();
    for (size_t i = 0; i < s->exported.params.size(); ++i) s->par[i] = s->exported.params[i].start;
    for (auto* a : {&s->y, &s->lead, &s->nbr, &s->tau, &s->msg, &s->est}) std::fill(a->begin(), a->end(), 0.0);
    std::fill(s->sel.begin(), s->sel.end(), 1.0);
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2Reset");
  }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (nvr && (!vr || !value)) return s->error("fmi2GetReal: null arrays");
    bool need_obs = false, need_act = false;
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s->reals.find(vr[i]);
      if (it == s->reals.end()) continue;
      const auto* arr = it->second.first;
      need_obs |= arr == &s->msg || arr == &s->est;
      need_act |= arr == &s->tau || arr == &s->sel;
    }
    if (s->mode == Mode::Failed && (need_obs || need_act))
      return s->error("the instance failed (" + s->failure + "); call fmi2Reset");
    // Without feedthrough the outputs are those of the last doStep; only before the first one is the
    // message the filter's start at the measurement set then (its torque is still zero).
    if (s->mode == Mode::Stepping) {
      if (need_act && s->feedthrough && !s->acted && !s->act()) return fmi2Error;
      if (need_obs && (s->feedthrough || s->k == 0) && !s->observed && !s->observe()) return fmi2Error;
    } else if (s->mode == Mode::Initialization && !s->feedthrough && !s->part && need_obs && !s->observed &&
               !s->initial_observe()) {
      return fmi2Error;
    }
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s->reals.find(vr[i]);
      if (it != s->reals.end()) {
        value[i] = (*it->second.first)[it->second.second];
        continue;
      }
      auto pt = s->param_of.find(vr[i]);
      if (pt == s->param_of.end() || s->exported.params[pt->second].integer)
        return s->error("fmi2GetReal: no Real variable has value reference " + std::to_string(vr[i]));
      value[i] = s->par[pt->second];
    }
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetReal");
  }
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (nvr && (!vr || !value)) return s->error("fmi2SetReal: null arrays");
    if (s->mode == Mode::Failed) return s->error("the instance failed (" + s->failure + "); call fmi2Reset");
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s->reals.find(vr[i]);
      if (it != s->reals.end()) {
        auto* arr = it->second.first;
        if (!s->is_input(arr)) return s->error("fmi2SetReal: " + s->vr_name(vr[i]) + " is an output");
        if (!std::isfinite(value[i])) {
          const int off = it->second.second;
          const std::string nm = s->part ? s->vr_name(vr[i])
                                 : arr == &s->y ? "y[" + std::to_string(off + 1) + "]"
                                 : arr == &s->lead ? s->lead_name(off) : s->nbr_name(off);
          return s->fail("input " + nm + " = " + std::to_string(value[i]) + " is not finite");
        }
        (*arr)[it->second.second] = value[i];
        if (arr == &s->y) s->observed = s->acted = false;  // recomputed from the point's start
        else s->acted = false;
        continue;
      }
      auto pt = s->param_of.find(vr[i]);
      if (pt == s->param_of.end() || s->exported.params[pt->second].integer)
        return s->error("fmi2SetReal: no Real variable has value reference " + std::to_string(vr[i]));
      if (s->mode != Mode::Instantiated && s->mode != Mode::Initialization)
        return s->error("parameter " + s->exported.params[pt->second].name + " is fixed after initialization");
      if (!std::isfinite(value[i]))
        return s->fail("parameter " + s->exported.params[pt->second].name + " is not finite");
      s->par[pt->second] = value[i];
      s->observed = s->acted = false;  // a provisional start (initial_observe) is made again
    }
    // observed/acted flags were cleared: the engine is restored from the point's snapshot when recomputed
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetReal");
  }
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (nvr && (!vr || !value)) return s->error("fmi2GetInteger: null arrays");
    for (size_t i = 0; i < nvr; ++i) {
      auto pt = s->param_of.find(vr[i]);
      if (pt == s->param_of.end() || !s->exported.params[pt->second].integer)
        return s->error("fmi2GetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
      value[i] = fmi2Integer(s->par[pt->second]);
    }
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetInteger");
  }
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (nvr && (!vr || !value)) return s->error("fmi2SetInteger: null arrays");
    for (size_t i = 0; i < nvr; ++i) {
      auto pt = s->param_of.find(vr[i]);
      if (pt == s->param_of.end() || !s->exported.params[pt->second].integer)
        return s->error("fmi2SetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
      if (s->mode != Mode::Instantiated && s->mode != Mode::Initialization)
        return s->error("parameter " + s->exported.params[pt->second].name + " is fixed after initialization");
      s->par[pt->second] = double(value[i]);
      s->observed = s->acted = false;
    }
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetInteger");
  }
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2Boolean[]) {
  try {
    return nvr ? unsupported(c, "fmi2GetBoolean (the FMU has no Boolean variables)") : fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetBoolean");
  }
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2Boolean[]) {
  try {
    return nvr ? unsupported(c, "fmi2SetBoolean (the FMU has no Boolean variables)") : fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetBoolean");
  }
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2String[]) {
  try {
    return nvr ? unsupported(c, "fmi2GetString (the FMU has no String variables)") : fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetString");
  }
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2String[]) {
  try {
    return nvr ? unsupported(c, "fmi2SetString (the FMU has no String variables)") : fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SetString");
  }
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state) {
  try {
    if (!c || !state) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->part) return unsupported(c, "fmi2GetFMUstate (a plant or leader FMU)");
    if (!s->eng) return s->error("fmi2GetFMUstate is available after fmi2ExitInitializationMode");
    if (s->mode == Mode::Failed) return s->error("the instance failed (" + s->failure + "); there is no state to save");
    SavedState* st = *state ? static_cast<SavedState*>(*state) : new SavedState();
    *st = s->save();
    *state = st;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetFMUstate");
  }
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->part) return unsupported(c, "fmi2SetFMUstate (a plant or leader FMU)");
    if (!state) return s->error("fmi2SetFMUstate: no state");
    if (!s->eng && s->mode == Mode::Instantiated) s->mode = Mode::Initialization;
    return s->restore(*static_cast<SavedState*>(state));
  } catch (...) {
    return guard_failure(c, "fmi2SetFMUstate");
  }
}

fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate* state) {
  try {
    if (state) {
      delete static_cast<SavedState*>(*state);
      *state = nullptr;
    }
    return fmi2OK;
  } catch (...) {
    return guard_failure(nullptr, "fmi2FreeFMUstate");
  }
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) {
  try {
    if (!c || !state || !size) return fmi2Error;
    *size = serialize(*static_cast<SavedState*>(state)).size();
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SerializedFMUstateSize");
  }
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte buf[], size_t size) {
  try {
    if (!c || !state || !buf) return fmi2Error;
    const auto bytes = serialize(*static_cast<SavedState*>(state));
    if (size < bytes.size())
      return as_instance(c)->error("fmi2SerializeFMUstate: the buffer holds " + std::to_string(size) +
                                   " bytes, the state needs " + std::to_string(bytes.size()));
    std::memcpy(buf, bytes.data(), bytes.size());
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2SerializeFMUstate");
  }
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size, fmi2FMUstate* state) {
  try {
    if (!c || !state) return fmi2Error;
    Instance* s = as_instance(c);
    if (!buf) return s->error("fmi2DeSerializeFMUstate: no buffer");
    auto st = std::make_unique<SavedState>();
    const std::string why = deserialize(buf, size, *st);
    if (!why.empty()) return s->error(why);
    if (st->guid != s->exported.guid) return s->error("the serialized state belongs to another FMU (GUID " + st->guid + ")");
    delete static_cast<SavedState*>(*state);
    *state = st.release();
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2DeSerializeFMUstate");
  }
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference[], size_t,
                                        const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]) {
  try {
    return unsupported(c, "fmi2GetDirectionalDerivative");
  } catch (...) {
    return guard_failure(c, "fmi2GetDirectionalDerivative");
  }
}

// ---- co-simulation
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                       const fmi2Real[]) {
  try {
    return unsupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
  } catch (...) {
    return guard_failure(c, "fmi2SetRealInputDerivatives");
  }
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                        fmi2Real[]) {
  try {
    return unsupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
  } catch (...) {
    return guard_failure(c, "fmi2GetRealOutputDerivatives");
  }
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean) {
  try {
    if (!c) return fmi2Error;
    Instance* s = as_instance(c);
    if (s->mode == Mode::Failed) return s->error("the instance failed (" + s->failure + "); call fmi2Reset");
    if (s->mode == Mode::Terminated) return s->error("fmi2DoStep after fmi2Terminate");
    if (s->mode != Mode::Stepping) return s->error("fmi2DoStep before fmi2ExitInitializationMode");
    // a whole number of sensor periods: the controller samples every h, with the inputs held between
    const double ratio = communicationStepSize / s->h;
    const double steps = std::round(ratio);
    if (!(steps >= 1 && steps <= 1e9 && std::fabs(ratio - steps) <= 1e-9 * steps))
      return s->error("the communication step must be a whole multiple of the sensor period h = " +
                      precise(s->h) + " s, got " + precise(communicationStepSize));
    if (!(std::fabs(currentCommunicationPoint - s->now()) <= 1e-6 * s->h))
      return s->error("fmi2DoStep from t = " + std::to_string(currentCommunicationPoint) + " s, but the FMU is at t = " +
                      std::to_string(s->now()) + " s");
    if (s->part) return s->step_part(long(steps));
    for (long i = 0; i < long(steps); ++i) {
      if (!s->acted && !s->act()) return fmi2Error;
      s->k += 1;
      s->observed = s->acted = s->obs_taken = s->act_taken = false;
    }
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2DoStep");
  }
}

fmi2Status fmi2CancelStep(fmi2Component c) {
  try { return unsupported(c, "fmi2CancelStep (doStep is synchronous)");
  } catch (...) {
    return guard_failure(c, "fmi2CancelStep");
  }
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind, fmi2Status*) {
  try {
    return unsupported(c, "fmi2GetStatus (doStep is synchronous)");
  } catch (...) {
    return guard_failure(c, "fmi2GetStatus");
  }
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real* value) {
  try {
    if (!c || !value) return fmi2Error;
    if (kind != fmi2LastSuccessfulTime) return unsupported(c, "fmi2GetRealStatus of this kind");
    *value = as_instance(c)->now();
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetRealStatus");
  }
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind, fmi2Integer*) {
  try {
    return unsupported(c, "fmi2GetIntegerStatus");
  } catch (...) {
    return guard_failure(c, "fmi2GetIntegerStatus");
  }
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean* value) {
  try {
    if (!c || !value) return fmi2Error;
    if (kind != fmi2Terminated) return unsupported(c, "fmi2GetBooleanStatus of this kind");
    *value = fmi2False;
    return fmi2OK;
  } catch (...) {
    return guard_failure(c, "fmi2GetBooleanStatus");
  }
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind, fmi2String*) {
  try {
    return unsupported(c, "fmi2GetStringStatus");
  } catch (...) {
    return guard_failure(c, "fmi2GetStringStatus");
  }
}

// ---- model exchange: not this FMU's interface, but every symbol is there
fmi2Status fmi2EnterEventMode(fmi2Component c) {
  try { return unsupported(c, "model exchange (fmi2EnterEventMode)");
  } catch (...) {
    return guard_failure(c, "fmi2EnterEventMode");
  }
}
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo*) {
  try {
    return unsupported(c, "model exchange (fmi2NewDiscreteStates)");
  } catch (...) {
    return guard_failure(c, "fmi2NewDiscreteStates");
  }
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
  try {
    return unsupported(c, "model exchange (fmi2EnterContinuousTimeMode)");
  } catch (...) {
    return guard_failure(c, "fmi2EnterContinuousTimeMode");
  }
}
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean, fmi2Boolean*, fmi2Boolean*) {
  try {
    return unsupported(c, "model exchange (fmi2CompletedIntegratorStep)");
  } catch (...) {
    return guard_failure(c, "fmi2CompletedIntegratorStep");
  }
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real) {
  try { return unsupported(c, "model exchange (fmi2SetTime)");
  } catch (...) {
    return guard_failure(c, "fmi2SetTime");
  }
}
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real[], size_t) {
  try {
    return unsupported(c, "model exchange (fmi2SetContinuousStates)");
  } catch (...) {
    return guard_failure(c, "fmi2SetContinuousStates");
  }
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real[], size_t) {
  try {
    return unsupported(c, "model exchange (fmi2GetDerivatives)");
  } catch (...) {
    return guard_failure(c, "fmi2GetDerivatives");
  }
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real[], size_t) {
  try {
    return unsupported(c, "model exchange (fmi2GetEventIndicators)");
  } catch (...) {
    return guard_failure(c, "fmi2GetEventIndicators");
  }
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real[], size_t) {
  try {
    return unsupported(c, "model exchange (fmi2GetContinuousStates)");
  } catch (...) {
    return guard_failure(c, "fmi2GetContinuousStates");
  }
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real[], size_t) {
  try {
    return unsupported(c, "model exchange (fmi2GetNominalsOfContinuousStates)");
  } catch (...) {
    return guard_failure(c, "fmi2GetNominalsOfContinuousStates");
  }
}

}  // extern "C"
