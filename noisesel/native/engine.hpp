// noisesel's compiled simulation core: the Python engine's design, in C++17 over Pinocchio.
//
// This header is the orchestration of a step; the algorithms live in headers of their own, each
// mirroring its Python twin:
//
//   config.hpp    EngineConfig: every setting, its visitor, its validation    <- noisesel/sim/native.py
//   linalg.hpp    cholesky, spd_solve, tria, linear_flow, sqrt_rate, combine   <- kernels.py, integrators.py
//   ukf.hpp       eqs. (5)-(9): weights, sigma points, moments, the update       <- ukf.py, kernels.py
//   iw.hpp        eqs. (11)-(15): the inverse-Wishart estimators                 <- noise.py, kernels.iw_step
//   law.hpp       eqs. (16)-(21): selection and the NTSM law                     <- selection.py, kernels.ntsm_law
//   plant.hpp     the plants, their process noise and measurement               <- plant.py, sim.py
//   topology.hpp  the graph's phases and the index of its links                <- graph.py
//   dynamics.hpp  Pinocchio's ABA, RNEA and M^-1 behind a narrow interface
//
// Two front ends drive an Engine: the Python extension (core.cpp: Engine::run over chunks of steps)
// and the native FMU (fmu/native: one local agent, stepped through observe, message, select and
// control).  Neither adds numerics of its own; both fill the same EngineConfig.
//
// Shapes (row-major, agent on the leading axis): n local agents, n_net agents in the network,
// m joints, L = 2m, p measured channels.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "config.hpp"
#include "dynamics.hpp"
#include "iw.hpp"
#include "law.hpp"
#include "plant.hpp"
#include "topology.hpp"
#include "ukf.hpp"

namespace noisesel {

// Runs body(a, slot) for a = 0 .. n-1, possibly from several threads; `slot` < threads names the
// calling thread's workspace.  The core itself has no threads: the extension gives it an OpenMP runner.
using ParallelFor = std::function<void(int n, int threads, const std::function<void(int a, int slot)>& body)>;

class Engine {
 public:
  // The followers' model, the configuration (validated here: a ConfigError lists every problem), and
  // the plants' model when it is not the followers' (robot.model_mass_scale).
  Engine(std::shared_ptr<const dyn::Model> model, const EngineConfig& cfg,
         std::shared_ptr<const dyn::Model> plant_model = nullptr);

  void set_parallel(ParallelFor runner) { parallel_ = std::move(runner); }

  const EngineConfig& config() const { return cfg_; }
  const Filter& filter() const { return filter_; }
  const Topology& topology() const { return topo_; }
  int n() const { return n_; }
  int n_net() const { return n_net_; }
  int m() const { return m_; }
  int p() const { return p_; }
  double h() const { return cfg_.sensor_period; }

  // ---- the start (FollowerEstimator.init): the plants at rest at q0 (n, m), the filters at y0 (n, p)
  void start(const double* q0, const double* y0);
  void start_filters(const double* y0);

  // ---- one step's parts, in the order of a step (FollowerController.observe, message, act)
  // step 1: the update with y (the engine's y, set by the caller) and the noise estimates at t;
  // the EventKind of a failure (its event last in events()), or 0
  int observe(double t);
  // step 2: what local agent a transmits (simulation.transmit) and uses as its own signals
  void message(int a, double* q_out, double* qd_out) const;
  const double* own_q(int a) const;
  const double* own_qd(int a) const;
  // step 3a: whether step k reselects (every T_ns), and local agent a's selection from the noise
  // levels nl[j * stride + k] of the agents it hears
  bool selection_due(long k) const { return k % every_ == 0; }
  // the consistency test's memory of the messages heard this step (n_net, m) each and of the local agents'
  // own as they sent them (n, m) each; a no-op for every other policy, and called at every step, a
  // selection refresh or not (FollowerController.act)
  void remember(const double* heard_q, const double* heard_qd, const double* heard_qdd, const double* own_q,
                const double* own_qd, const double* own_qdd);
  void select(int a, const double* nl, int stride, const double* heard_q, int phase);
  // step 3b-c and the prediction: agent a's law on the messages it hears (n_net, m) and the leader's
  // q0, qd0, qdd0 (3m), its torque tau = RNEA(q, qd, D^-1 u), and its filter's prediction to t + h;
  // false when the filter's covariance is not finite
  bool control(int a, int slot, int phase, const double* heard_q, const double* heard_qd, const double* heard_qdd,
               const double* lead, double t);
  // the plant of agent a over [t, t + h] with its applied torque
  void plant(int a, int slot);

  // ---- a simulation: steps k .. k1 (inclusive; the last step records but does not advance when `last`)
  // zs (K+1, n, p) the scaled measurement noise (with the sensor faults), w (K, n, 2m) the process-noise
  // increments or null, lead (K+1, 3, m) the leader's q0, qd0, qdd0, lies (K+1, n, 2m) the byzantine agents'
  // q and qd lies (faults.lie_*) or null.  Every dec steps row k / dec of the records is written.
  // (T, n, m) each, but links: (T, n, n_net) or null (scenario.link_weights)
  struct Record { double *q, *qd, *q_hat, *qd_hat, *tau, *noise_level, *selection, *isolated, *s, *links = nullptr; };
  // returns (status, steps done): status 0, or the EventKind of the failure (its event last in events())
  std::pair<int, long> run(long k1, bool last, int dec, const double* zs, const double* w, const double* lead,
                           const Record& rec, const double* lies = nullptr);
  // the filters alone over ys (steps, n, p), torque held (noisesel bench); status as run's
  int filter_steps(const double* ys, long steps);

  // diag Omega_j as received in phase s: sum_i A_ij Omega_ij / sum_i A_ij over the local agents i
  // (1 where nobody listens), out (n_net, m); and, unless null, the share of j's sound listeners (without a
  // fault, faults.agents) that give its joint the weight 0 (0 where none listens), isolated (n_net, m)
  // (scenario.received_selection)
  void received_selection(int s, double* out, double* isolated = nullptr) const;

  // ---- Assumption 2 on the selected graph (graph.CutLog), for a whole network (n == n_net)
  struct Cut { long k; int joint; std::vector<int> agents; };  // agents: 1-based, cut off from the leader
  std::vector<Cut>& cuts() { return cuts_; }
  void check_cuts(long k_now, int phase);

  Events& events() { return events_; }
  long k() const { return k_; }

  // ---- the evolving state, for save and restore: f(name, std::vector<double>& | long& | int&)
  template <class F>
  void state_fields(F&& f) {
    omega_dirty_ = true;  // a restore may change Omega: the next Assumption 2 check runs in full
    f("q", q_); f("v", v_); f("mean", mean_); f("cov", cov_); f("qdd_hat", qdd_hat_); f("qdd_var", qdd_var_);
    f("R", R_); f("V", V_); f("omega", omega_); f("tau", tau_); f("y", y_); f("k", k_);
    iwR_.state_fields([&](const char* nm, auto& x) { f((std::string("iwR.") + nm).c_str(), x); });
    iwV_.state_fields([&](const char* nm, auto& x) { f((std::string("iwV.") + nm).c_str(), x); });
    f("consistency.heard.last", cons_.heard.last); f("consistency.heard.ring", cons_.heard.ring);
    f("consistency.heard.total", cons_.heard.total); f("consistency.own.last", cons_.own.last);
    f("consistency.own.ring", cons_.own.ring); f("consistency.own.total", cons_.own.total);
    f("consistency.count", cons_.count);
  }
  // whether a restored state may be stepped ("" when it may): sizes, window positions, counts
  std::string invariant_problem() const;

  // the state's arrays, by name (the extension's view, and the FMU's inputs and outputs)
  std::vector<double>& y() { return y_; }
  const std::vector<double>& mean() const { return mean_; }
  const std::vector<double>& R() const { return R_; }
  const std::vector<double>& tau() const { return tau_; }
  const std::vector<double>& omega() const { return omega_; }
  const std::vector<double>& qdd_hat() const { return qdd_hat_; }
  std::vector<double>& q() { return q_; }
  std::vector<double>& v() { return v_; }
  std::vector<double>* array(const std::string& name);  // q, v, mean, cov, ..., or null

 private:
  void for_agents(const std::function<void(int a, int slot)>& body);
  Scratch& work(int slot);
  AgentFilter agent_filter(int a);
  bool predict(int a, int slot, double t);
  bool update(int a, int slot);

  EngineConfig cfg_;
  std::shared_ptr<const dyn::Model> model_, plant_model_;
  int n_, n_net_, m_, L_, p_;
  long every_;
  Filter filter_;
  PlantSettings plant_;
  LawSettings law_;
  Topology topo_;
  ParallelFor parallel_;
  std::vector<dyn::Data> datas_, plant_datas_;  // one per thread slot
  std::vector<Scratch> scratch_;
  Events events_;

  // the evolving state
  std::vector<double> q_, v_, mean_, cov_, qdd_hat_, qdd_var_, R_, V_, omega_, tau_, y_, s_now_;
  long k_ = 0;
  IW iwR_, iwV_;
  Consistency cons_;  // selection.kind = consistency (else empty)
  std::vector<double> tau_applied_;                     // (n, m) the Jacobi exchange's torque of the last step
  std::vector<double> sent_q_, sent_qd_, sent_qdd_, sent_R_;  // the last d + 1 messages (a delay of d)
  // the faults (faults.*; the simulation's alone, so not in state_fields): the stuck readings held (n, m), and
  // the noise levels sent when some agent lies (n, p)
  std::vector<double> stuck_y_, msg_R_, own_q_, own_qd_;  // own_*: the messages as sent, before any lie
  bool faulty(int i) const { return !cfg_.faults_agents.empty() && cfg_.faults_agents[size_t(i)] == 1.0; }
  void hold_stuck(long k);  // the stuck readings of sample k in y_ (noisesel/sim/faults.py Faults.hold)
  void lie(long k, const double* lies);  // the byzantine messages of step k (Faults.lie)
  // work arrays of a step (sized once)
  std::vector<double> innovation_, correction_, hph_, zeros_L_, msg_q_, msg_qd_, msg_qdd_, self_q_, self_qd_, acc_,
      posterior_;
  std::vector<char> ok_;
  // the Assumption 2 bookkeeping
  std::vector<Cut> cuts_;
  bool omega_dirty_ = true;
  int phase_checked_ = -1;
  std::vector<char> reached_, cut_state_;
  std::vector<int> queue_;
};

}  // namespace noisesel
