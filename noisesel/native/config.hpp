// The compiled core's one configuration contract: every setting of the engine, declared once.
//
// EngineConfig is what both front ends hand to an Engine: the Python extension fills it from the
// dict that noisesel/sim/native.py builds (engine_config), the native FMU reads it from its
// resources/engine.txt.  Both go through the same field visitor (EngineConfig::visit), as Drake's
// *Config structs do with Serialize: a new setting is one line here and one key on the Python side
// (tests/test_native.py holds the two key sets equal).
//
// Keys are the TOML paths of the config fields they come from wherever one exists
// (controller.kappa, selection.xi, estimator.ukf.mu, ...), so that an FMU's tunable parameter of that
// name sets exactly this field.  The others are values the scenario derives (n, n_net, the tableaus,
// the graph's phases).
//
// Shapes, row-major: n local agents (the filters this engine runs), n_net agents in the network,
// m joints (the model's nv), L = 2m states, p measured channels (m or 2m), S topology phases,
// s Runge-Kutta stages.
//
// problems() is the one validator of these values; the pydantic models state the same rules for the
// fields a user sets (tests/test_native.py holds them equal on sample values).
#pragma once

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace noisesel {

// ------------------------------------------------------------------ named choices
// Every choice is an enum class whose names are the config's own spellings.
enum class EstimatorKind : int { Cumulative, Window, Forgetting };
enum class UkfForm : int { Covariance, SquareRoot };
enum class Measure : int { Full, Position };
enum class SelectionKind : int { AllNeighbors, NoiseThreshold, WMSR, Consistency, Huber };
enum class Bae : int { Zero, Std, Variance };
enum class NoReference : int { AllNeighbors, Coast };
enum class NeighborAcceleration : int { Estimate, None };
enum class Transmit : int { Estimate, Measurement, MeasuredPosition };
enum class SelfSignal : int { Estimate, Measurement };
enum class Exchange : int { Ordered, Jacobi };
enum class NoiseLaw : int { Gaussian, StudentT, Outliers, AR1 };

template <class E>
struct EnumNames;  // names: the spelling of each value, in the enum's order

template <> struct EnumNames<EstimatorKind> {
  static constexpr std::array<const char*, 3> names{"inverse-wishart", "inverse-wishart-window",
                                                    "inverse-wishart-forgetting"};
};
template <> struct EnumNames<UkfForm> { static constexpr std::array<const char*, 2> names{"covariance", "square-root"}; };
template <> struct EnumNames<Measure> { static constexpr std::array<const char*, 2> names{"full", "position"}; };
template <> struct EnumNames<SelectionKind> {
  static constexpr std::array<const char*, 5> names{"all-neighbors", "noise-threshold", "w-msr", "consistency",
                                                    "huber"};
};
template <> struct EnumNames<Bae> { static constexpr std::array<const char*, 3> names{"zero", "std", "variance"}; };
template <> struct EnumNames<NoReference> { static constexpr std::array<const char*, 2> names{"all-neighbors", "coast"}; };
template <> struct EnumNames<NeighborAcceleration> {
  static constexpr std::array<const char*, 2> names{"estimate", "none"};
};
template <> struct EnumNames<Transmit> {
  static constexpr std::array<const char*, 3> names{"estimate", "measurement", "measured-position"};
};
template <> struct EnumNames<SelfSignal> { static constexpr std::array<const char*, 2> names{"estimate", "measurement"}; };
template <> struct EnumNames<Exchange> { static constexpr std::array<const char*, 2> names{"ordered", "jacobi"}; };
template <> struct EnumNames<NoiseLaw> {
  static constexpr std::array<const char*, 4> names{"gaussian", "student-t", "outliers", "ar1"};
};

template <class E>
const char* name_of(E e) {
  const auto i = static_cast<size_t>(e);
  return i < EnumNames<E>::names.size() ? EnumNames<E>::names[i] : "?";
}

// the value called `name`; false when there is none
template <class E>
bool parse_enum(const std::string& name, E& out) {
  for (size_t i = 0; i < EnumNames<E>::names.size(); ++i)
    if (name == EnumNames<E>::names[i]) {
      out = static_cast<E>(i);
      return true;
    }
  return false;
}

// ------------------------------------------------------------------ problems
struct Problem {
  std::string key;      // the EngineConfig key (or the resource file's), as the user would name it
  std::string message;
};

// A configuration that cannot make an engine: every problem, as "key: message" lines.
class ConfigError : public std::invalid_argument {
 public:
  explicit ConfigError(std::vector<Problem> problems_);
  const std::vector<Problem>& problems() const { return problems_; }

 private:
  std::vector<Problem> problems_;
};

// eqs. (5)-(6): the spread c = sqrt(L + lambda) and the weights (ukf.unscented_weights)
struct UnscentedWeights {
  double lambda = 0.0;
  double spread = 0.0;        // c, the sigma points' distance in units of the factor's columns
  double weight = 0.0;        // W^m_i = W^c_i = 1 / (2 (L + lambda)), i > 0
  double central_cov = 0.0;   // W^c_0 = lambda / (L + lambda) + 1 - mu^2 + varsigma
};
UnscentedWeights unscented_weights(int L, double kappa, double mu, double varsigma);

// A Butcher tableau: a (s, s) strictly lower triangular (row r: the coefficients of the stages
// before r), b (s).  Zero coefficients are skipped in the stage sums (integrators.combine).
struct Tableau {
  std::vector<double> a, b;
  int stages() const { return int(b.size()); }
  double at(int row, int col) const { return a[size_t(row) * b.size() + size_t(col)]; }
};

// ====================================================================== the configuration
struct EngineConfig {
  // ---- dimensions and timing
  int n = 1;                    // local agents
  int n_net = 1;                // agents in the network (the inbox rows)
  double sensor_period = 1e-3;  // h (s): the control and sensor period
  int threads = 1;              // worker threads over the local agents (the extension's; an FMU uses 1)
  double noise_quantum = 0.0;   // the position sensors' resolution (rad): y_q rounded to a multiple; 0 = none

  // ---- the filter (section 3.1)
  double ukf_kappa = 0.0, ukf_mu = 1e-3, ukf_varsigma = 2.0;  // eq. (5)
  UkfForm ukf_form = UkfForm::Covariance;
  Measure ukf_measure = Measure::Full;
  bool ukf_shared_q = true;
  Tableau ukf_tableau;          // the moment ODEs' scheme
  int ukf_substeps = 1;
  double ukf_initial_velocity_variance = 1.0;
  std::vector<double> process_noise_density;  // (L) V, state^2/s
  bool process_noise_estimate = false;

  // ---- the noise estimators (section 3.2): R, and V when estimated, share these
  EstimatorKind estimator_kind = EstimatorKind::Cumulative;
  double estimator_p = 1.0;
  double estimator_prior_shape = 1.0;
  double estimator_floor = 1e-12;
  int estimator_window = 1;           // the window's length (inverse-wishart-window)
  double estimator_forgetting = 0.99; // lambda (inverse-wishart-forgetting)
  bool estimator_bias_correction = false;   // R only
  std::vector<double> estimator_prior_scale;  // (n, p) Diag(Phi0) of R, or empty: derived from nominal_R
  std::vector<double> estimator_nominal_R;    // (n, p) the first noise phase's variances (a derived prior)

  // ---- selection (eqs. 16-17)
  SelectionKind selection_kind = SelectionKind::NoiseThreshold;
  double selection_period = 0.1;      // T_ns (s): a whole multiple of h
  std::vector<double> selection_xi;   // (m)
  std::vector<double> selection_readmit;  // (m) hysteresis: a dropped joint stays out while omega >= this; empty: none
  int selection_f = 0;                // w-msr: the neighbours' values trimmed on each side of the own, per joint
  int selection_window = 0;           // consistency: W, the squared innovations summed (else 0)
  double selection_high = 0.0;        // consistency: a sender passes while S_j <= high S_own ...
  double selection_low = 0.0;         // ... and S_j >= low S_own (noisesel/model/consistency.py bounds)
  double selection_c = 0.0;           // huber: Huber's constant c (else 0)

  // ---- the controller (eqs. 18-21)
  std::vector<double> controller_alpha, controller_beta, controller_kappa;  // (n)
  Bae controller_bae = Bae::Std;
  double controller_bae_scale = 1.0;
  double controller_boundary_layer = 0.0;
  NoReference controller_no_reference = NoReference::AllNeighbors;
  NeighborAcceleration controller_neighbor_acceleration = NeighborAcceleration::Estimate;
  bool controller_kappa_matching = false;

  // ---- signals, timing of the exchange, the plant
  Transmit simulation_transmit = Transmit::Estimate;
  SelfSignal simulation_self_signal = SelfSignal::Estimate;
  int simulation_message_delay = 0;   // steps
  Exchange simulation_exchange = Exchange::Ordered;
  Tableau plant_tableau;
  int simulation_plant_substeps = 1;

  // ---- faults (noisesel/sim/faults.py; the bias, drift and outlier faults are in the run's zs): the
  // simulation's alone, empty in an FMU, whose master applies them.  Each is empty or (n, m).
  std::vector<double> faults_stuck_start;      // the sample from which a joint's position reading is held, or -1
  std::vector<double> faults_lie_start;        // the step from which a joint's message is a lie, or -1
  std::vector<double> faults_lie_noise_level;  // the omega a liar reports for that joint
  std::vector<double> faults_lie_fixed;        // 1: it reports the lie's position (q' its second half), 0: q + lie
  std::vector<double> faults_agents;           // (n) 1 for an agent with a fault of any kind (the records' sound
                                               // listeners are the others), or empty: none

  // ---- the scenario's time-driven inputs (inputs.hpp, drawn from streams.hpp): what the plants sense and
  // the leader plays.  The follower engine reads none of them; a front end that does not draw or play them
  // leaves them empty (the extension's engines, a follower FMU).
  double simulation_seed = 0.0;             // the seed of every stream: a whole number in [0, 2^53)
  std::vector<double> noise_streams;        // (n) each local agent's 0-based index in the network (its streams)
  NoiseLaw noise_law = NoiseLaw::Gaussian;  // the sensor noise's law (noisesel/config/schema.py NoiseSection)
  double noise_dof = 3.0;                   // student-t: nu > 2
  double noise_fraction = 0.01;             // outliers: the share of samples replaced
  double noise_scale = 10.0;                // outliers: their standard deviation, in scheduled ones
  double noise_rho = 0.9;                   // ar1: the correlation of successive samples
  std::vector<double> noise_phase_start;    // (P) the first step of each noise phase: 0, then increasing
  std::vector<double> noise_std;            // (P, n, p) the readings' scheduled standard deviations, or empty
  std::vector<double> noise_process;        // (L) the plants' process-noise density (state^2/s), or empty: none
  std::vector<double> faults_sensor;        // (F, 8) the bias, drift and outlier faults, one row per joint:
                                            // kind (0 bias, 1 drift, 2 outliers), local agent, joint, first
                                            // sample, value (offset, rate or fraction), scale, the fault's
                                            // index (its stream), the joint's place among the fault's joints
  std::vector<double> leader_offset, leader_amplitude, leader_frequency, leader_phase;  // (m) each, or empty

  // ---- the graph
  std::vector<double> graph_leader;     // (n) b_i
  std::vector<double> graph_times;      // (S) the phases' start times, the first 0, increasing
  std::vector<double> graph_adjacency;  // (S, n, n_net) the local agents' rows of A in each phase

  // f(key, field, doc) for every setting, in a fixed order: the one list of keys.
  template <class Self, class F>
  static void visit(Self& c, F&& f) {
    f("n", c.n, "local agents: the filters this engine runs");
    f("n_net", c.n_net, "agents in the network");
    f("noise.sensor_period", c.sensor_period, "h (s), the sensor and control period");
    f("robot.threads", c.threads, "worker threads over the local agents");
    f("noise.quantum", c.noise_quantum, "the position sensors' resolution (rad), 0 = none");
    f("estimator.ukf.kappa", c.ukf_kappa, "kappa of eq. (5)");
    f("estimator.ukf.mu", c.ukf_mu, "mu of eq. (5)");
    f("estimator.ukf.varsigma", c.ukf_varsigma, "varsigma of eq. (5)");
    f("estimator.ukf.form", c.ukf_form, "propagate P, or its lower factor S");
    f("estimator.ukf.measure", c.ukf_measure, "full: y = [q, qd] + r; position: y = q + r");
    f("estimator.ukf.shared_q", c.ukf_shared_q, "one M^-1(q) for the sigma points that share the mean's q");
    f("estimator.ukf.a", c.ukf_tableau.a, "(s, s) the moment ODEs' Runge-Kutta coefficients");
    f("estimator.ukf.b", c.ukf_tableau.b, "(s) their weights");
    f("estimator.ukf.substeps", c.ukf_substeps, "integrator steps per sensor period");
    f("estimator.ukf.initial_velocity_variance", c.ukf_initial_velocity_variance,
      "P0 of the unmeasured velocities (measure = position)");
    f("estimator.process_noise.density", c.process_noise_density, "(L) the spectral density of V");
    f("estimator.process_noise.estimate", c.process_noise_estimate, "estimate V online (eq. 13)");
    f("estimator.kind", c.estimator_kind, "the inverse-Wishart memory");
    f("estimator.p", c.estimator_p, "p of the mode, eq. (15)");
    f("estimator.prior_shape", c.estimator_prior_shape, "epsilon0 of eq. (11)");
    f("estimator.floor", c.estimator_floor, "the smallest variance an estimate takes");
    f("estimator.window", c.estimator_window, "N, the samples remembered (inverse-wishart-window)");
    f("estimator.forgetting", c.estimator_forgetting, "lambda (inverse-wishart-forgetting)");
    f("estimator.bias_correction", c.estimator_bias_correction, "subtract diag(H P- H^T) from R's samples");
    f("estimator.prior_scale", c.estimator_prior_scale, "(n, p) Diag(Phi0) of R, or empty");
    f("estimator.nominal_R", c.estimator_nominal_R, "(n, p) the noise a derived Phi0 starts R at");
    f("selection.kind", c.selection_kind, "the policy");
    f("selection.period", c.selection_period, "T_ns (s), a whole multiple of h");
    f("selection.xi", c.selection_xi, "(m) the threshold");
    f("selection.readmit", c.selection_readmit, "(m) the readmission level (<= xi) of a dropped joint, or empty");
    f("selection.f", c.selection_f, "F of w-msr: the values trimmed above and below the own, per joint; else 0");
    f("selection.window", c.selection_window, "W of consistency: the squared innovations summed; else 0");
    f("selection.high", c.selection_high, "consistency: the largest S_j / S_own that passes");
    f("selection.low", c.selection_low, "consistency: the smallest S_j / S_own that passes");
    f("selection.c", c.selection_c, "huber: Huber's constant c, in standard deviations; else 0");
    f("controller.alpha", c.controller_alpha, "(n) alpha = p/q, odd p and q, in (1, 2)");
    f("controller.beta", c.controller_beta, "(n) beta > 0");
    f("controller.kappa", c.controller_kappa, "(n) kappa > 0 (rad/s^2)");
    f("controller.bae", c.controller_bae, "B^ae from the own acceleration spread");
    f("controller.bae_scale", c.controller_bae_scale, "B^ae's multiplier");
    f("controller.boundary_layer", c.controller_boundary_layer, "phi: sat(s/phi) for phi > 0, else sgn(s)");
    f("controller.no_reference", c.controller_no_reference, "a joint with D = 0");
    f("controller.neighbor_acceleration", c.controller_neighbor_acceleration,
      "feed the neighbours' estimated accelerations forward");
    f("controller.kappa_matching", c.controller_kappa_matching,
      "keep the switching amplitude (B^ae + kappa)/D at its value with every neighbour");
    f("simulation.transmit", c.simulation_transmit, "what the message carries as q and qd");
    f("simulation.self_signal", c.simulation_self_signal, "what an agent uses as its own q and qd");
    f("simulation.message_delay", c.simulation_message_delay, "the steps a message takes");
    f("simulation.exchange", c.simulation_exchange, "jacobi: messages and torques one step later");
    f("plant.a", c.plant_tableau.a, "(s, s) the plants' Runge-Kutta coefficients");
    f("plant.b", c.plant_tableau.b, "(s) their weights");
    f("simulation.plant_substeps", c.simulation_plant_substeps, "plant steps per sensor period");
    f("faults.stuck_start", c.faults_stuck_start, "(n, m) the sample from which a reading is held, -1: none; or empty");
    f("faults.lie_start", c.faults_lie_start, "(n, m) the step from which a message is a lie, -1: none; or empty");
    f("faults.lie_noise_level", c.faults_lie_noise_level, "(n, m) the omega a liar reports; or empty");
    f("faults.lie_fixed", c.faults_lie_fixed, "(n, m) 1: a fixed lie, 0: the true q plus the lie; or empty");
    f("faults.agents", c.faults_agents, "(n) 1 for an agent with a fault of any kind, else 0; or empty");
    f("simulation.seed", c.simulation_seed, "the seed of every random stream, a whole number in [0, 2^53)");
    f("noise.streams", c.noise_streams, "(n) each local agent's index in the network (its streams), or empty");
    f("noise.distribution.kind", c.noise_law, "the sensor noise's law");
    f("noise.distribution.dof", c.noise_dof, "student-t: nu > 2");
    f("noise.distribution.fraction", c.noise_fraction, "outliers: the share of samples replaced");
    f("noise.distribution.scale", c.noise_scale, "outliers: their standard deviation, in scheduled ones");
    f("noise.distribution.rho", c.noise_rho, "ar1: the correlation of successive samples");
    f("noise.phase_start", c.noise_phase_start, "(P) the first step of each noise phase, or empty");
    f("noise.std", c.noise_std, "(P, n, p) the readings' scheduled standard deviations, or empty");
    f("noise.process", c.noise_process, "(L) the plants' process-noise density, or empty");
    f("faults.sensor", c.faults_sensor, "(F, 8) the bias, drift and outlier faults, one row per joint; or empty");
    f("leader.offset", c.leader_offset, "(m) the sinusoid's centre, or empty: no leader");
    f("leader.amplitude", c.leader_amplitude, "(m) its amplitude, or empty");
    f("leader.frequency", c.leader_frequency, "(m) its angular frequency, or empty");
    f("leader.phase", c.leader_phase, "(m) its phase, or empty");
    f("graph.leader", c.graph_leader, "(n) the leader links b_i");
    f("graph.times", c.graph_times, "(S) the topology phases' start times (s)");
    f("graph.adjacency", c.graph_adjacency, "(S, n, n_net) the local agents' rows of A");
  }

  // ---- derived values (the one place each is computed)
  int p(int m) const { return ukf_measure == Measure::Full ? 2 * m : m; }
  int phases() const { return int(graph_times.size()); }
  long selection_every() const;        // T_ns / h, at least 1
  int heard_delay() const {            // the steps between a message and the step that acts on it
    return simulation_message_delay + (simulation_exchange == Exchange::Jacobi ? 1 : 0);
  }
  bool torque_delay() const { return simulation_exchange == Exchange::Jacobi; }
  double ff_gain() const { return controller_neighbor_acceleration == NeighborAcceleration::Estimate ? 1.0 : 0.0; }

  // Every problem of these values for a model of m joints; empty when an Engine can be built.
  std::vector<Problem> problems(int m) const;
  // the same, thrown as a ConfigError when there is any
  void validate(int m) const;
  // the problems of the inputs section alone (what a plant, the leader or the extension's draws read)
  std::vector<Problem> input_problems(int m) const;
  // Setting `key`, entry `index` of a vector setting, := value, as an FMU parameter sets it: "" or why not
  // (not a setting, not a whole number, no such entry, a choice); validity is problems()'s to judge.
  std::string set_value(const std::string& key, int index, double value);
};

// The odd-ratio rule of eq. (20) for one alpha: "" and its value p/q in *out, or what is wrong.
std::string odd_ratio_problem(double x, double* out);

// ------------------------------------------------------------------ text form (the FMU's resources)
// One line per key: the key, then its values (numbers with every digit a double needs, choices by
// name, booleans as true/false); '#' starts a comment line.
std::string to_text(const EngineConfig& cfg);

// Read text into cfg: every key of the visitor exactly once, nothing else.  Returns the problems
// (a line that does not parse, an unknown, repeated or missing key); cfg is complete only when empty.
// `what` names the text in messages (e.g. "engine.txt").  Reads at most kMaxTextBytes.
std::vector<Problem> from_text(const std::string& text, EngineConfig& cfg, const std::string& what);

constexpr size_t kMaxTextBytes = size_t(64) << 20;  // a resource file larger than this is refused
constexpr size_t kMaxValues = size_t(1) << 24;      // values of one key

// "key: message" lines
std::string describe(const std::vector<Problem>& problems);

}  // namespace noisesel
