// The engine's step (engine.hpp), in the order of noisesel/sim/scenario.py Scenario._run.
#include "engine.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace noisesel {

namespace {
int status_of(EventKind k) { return int(k); }
}  // namespace

Engine::Engine(std::shared_ptr<const dyn::Model> model, const EngineConfig& cfg,
               std::shared_ptr<const dyn::Model> plant_model)
    : cfg_(cfg), model_(std::move(model)), plant_model_(std::move(plant_model)) {
  if (!model_) throw std::invalid_argument("the engine needs a robot model");
  m_ = model_->nv();
  cfg_.validate(m_);
  if (plant_model_ && plant_model_->nv() != m_)
    throw ConfigError({{"robot.model_mass_scale", "the plants' model has " + std::to_string(plant_model_->nv()) +
                                                      " joints, the followers' " + std::to_string(m_)}});
  n_ = cfg_.n;
  n_net_ = cfg_.n_net;
  L_ = 2 * m_;
  p_ = cfg_.p(m_);
  every_ = cfg_.selection_every();
  filter_ = Filter(cfg_, m_);
  plant_ = PlantSettings(cfg_.plant_tableau, cfg_.simulation_plant_substeps, cfg_.sensor_period);
  law_ = LawSettings(cfg_);
  topo_ = Topology(cfg_);
  for (int i = 0; i < cfg_.threads; ++i) {
    datas_.emplace_back(model_);
    if (plant_model_) plant_datas_.emplace_back(plant_model_);
  }
  scratch_.resize(size_t(cfg_.threads));
  const size_t n = size_t(n_), m = size_t(m_), L = size_t(L_), p = size_t(p_);
  q_.assign(n * m, 0.0); v_.assign(n * m, 0.0); mean_.assign(n * L, 0.0); cov_.assign(n * L * L, 0.0);
  qdd_hat_.assign(n * m, 0.0); qdd_var_.assign(n * m, 0.0); R_.assign(n * p, 0.0); V_.assign(n * L, 0.0);
  omega_.assign(n * size_t(n_net_) * m, 1.0); tau_.assign(n * m, 0.0); y_.assign(n * p, 0.0);
  s_now_.assign(n * m, 0.0); tau_applied_.assign(n * m, 0.0);
  innovation_.assign(n * p, 0.0); correction_.assign(n * L, 0.0); hph_.assign(n * p, 0.0); zeros_L_.assign(n * L, 0.0);
  ok_.assign(n, 1);
  const size_t net = size_t(n_net_) * m;
  msg_q_.assign(net, 0.0); msg_qd_.assign(net, 0.0); msg_qdd_.assign(net, 0.0);
  self_q_.assign(n * m, 0.0); self_qd_.assign(n * m, 0.0); acc_.assign(n * m, 0.0); posterior_.assign(n * L, 0.0);
  if (cfg_.selection_kind == SelectionKind::Consistency) {
    cons_.reset(cfg_.selection_window, n_net_, n_, m_);
    own_q_.assign(n * m, 0.0);
    own_qd_.assign(n * m, 0.0);
  }
  if (!cfg_.faults_stuck_start.empty()) stuck_y_.assign(n * m, 0.0);
  if (!cfg_.faults_lie_start.empty()) msg_R_.assign(n * p, 0.0);
  // the noise estimators: R's prior given or derived from the first noise phase, V's derived from its
  // density (eq. 13's samples estimate V h): _InverseWishartBase.build_for
  const bool derived = cfg_.estimator_prior_scale.empty();
  iwR_.configure(cfg_, n_, p_, derived ? cfg_.estimator_nominal_R : cfg_.estimator_prior_scale, derived);
  iwR_.bias_correction = cfg_.estimator_bias_correction;
  if (cfg_.process_noise_estimate) {
    std::vector<double> base(n * L);
    for (size_t a = 0; a < n; ++a)
      for (size_t i = 0; i < L; ++i) base[a * L + i] = cfg_.process_noise_density[i] * cfg_.sensor_period;
    iwV_.configure(cfg_, n_, L_, base, true);
  }
}

// ------------------------------------------------------------------ helpers
void Engine::for_agents(const std::function<void(int, int)>& body) {
  if (cfg_.threads > 1 && parallel_) {
    parallel_(n_, cfg_.threads, body);
    return;
  }
  for (int a = 0; a < n_; ++a) body(a, 0);
}

Scratch& Engine::work(int slot) {
  Scratch& w = scratch_[size_t(slot)];
  if (!w.fits(L_, filter_.tab.stages(), plant_.tab.stages()))
    w.resize(m_, L_, filter_.N, filter_.tab.stages(), plant_.tab.stages());
  return w;
}

AgentFilter Engine::agent_filter(int a) {
  const size_t ua = size_t(a);
  return {&mean_[ua * L_], &cov_[ua * L_ * L_], &tau_[ua * m_], &V_[ua * L_], &qdd_hat_[ua * m_], &qdd_var_[ua * m_],
          a};
}

bool Engine::predict(int a, int slot, double t) {
  Scratch& sc = work(slot);
  dyn::Data& d = datas_[size_t(slot)];
  const AgentFilter af = agent_filter(a);
  return with_size(m_, [&](auto M) { return noisesel::predict<decltype(M)::value>(filter_, d, sc, events_, af, t); });
}

bool Engine::update(int a, int slot) {
  Scratch& sc = work(slot);
  const size_t ua = size_t(a);
  double* ma = &mean_[ua * L_];
  double* Pa = &cov_[ua * L_ * L_];
  const double* yk = &y_[ua * p_];
  const double* Ra = &R_[ua * p_];
  double* inn = &innovation_[ua * p_];
  double* cor = &correction_[ua * L_];
  double* hp = &hph_[ua * p_];
  if (filter_.sqrt_form) return sqrt_update(filter_, sc, ma, Pa, yk, Ra, inn, cor, hp);
  return with_size(m_, [&](auto M) {
    constexpr int M_ = decltype(M)::value;
    return p_ == L_ ? noisesel::update<M_, 2 * M_>(filter_, sc, ma, Pa, yk, Ra, inn, cor, hp)
                    : noisesel::update<M_, M_>(filter_, sc, ma, Pa, yk, Ra, inn, cor, hp);
  });
}

// ------------------------------------------------------------------ the start (FollowerEstimator.init)
void Engine::start_filters(const double* y0) {
  std::copy(y0, y0 + size_t(n_) * p_, y_.begin());
  hold_stuck(0);
  iwR_.reset();
  iwR_.estimate(R_.data());
  for (int a = 0; a < n_; ++a) {
    const size_t ua = size_t(a);
    std::fill(&mean_[ua * L_], &mean_[ua * L_] + L_, 0.0);
    for (int i = 0; i < p_; ++i) mean_[ua * L_ + i] = y_[ua * p_ + i];
    initial_covariance(filter_, &R_[ua * p_], cfg_.ukf_initial_velocity_variance, &cov_[ua * L_ * L_]);
  }
  if (cfg_.process_noise_estimate) {
    iwV_.reset();
    iwV_.estimate(V_.data());
    for (double& x : V_) x = x / cfg_.sensor_period;
  } else {
    for (int a = 0; a < n_; ++a)
      std::copy(cfg_.process_noise_density.begin(), cfg_.process_noise_density.end(), V_.begin() + size_t(a) * L_);
  }
  std::fill(omega_.begin(), omega_.end(), 1.0);
  omega_dirty_ = true;
  std::fill(tau_.begin(), tau_.end(), 0.0);
  std::fill(qdd_hat_.begin(), qdd_hat_.end(), 0.0);
  std::fill(qdd_var_.begin(), qdd_var_.end(), 0.0);
  k_ = 0;
  events_.clear();
}

void Engine::start(const double* q0, const double* y0) {
  std::copy(q0, q0 + size_t(n_) * m_, q_.begin());
  std::fill(tau_applied_.begin(), tau_applied_.end(), 0.0);
  std::fill(v_.begin(), v_.end(), 0.0);
  start_filters(y0);
}

// ------------------------------------------------------------------ step 1: the update (FollowerEstimator.update)
int Engine::observe(double t) {
  for (int a = 0; a < n_; ++a)
    if (!all_finite(&cov_[size_t(a) * L_ * L_], L_ * L_)) {
      events_.push({EventKind::PriorNotFinite, a, t, 0.0});
      return status_of(EventKind::PriorNotFinite);
    }
  for_agents([&](int a, int slot) { ok_[size_t(a)] = update(a, slot) ? 1 : 0; });
  for (int a = 0; a < n_; ++a)
    if (!ok_[size_t(a)]) {
      events_.push({EventKind::InnovationSingular, a, t, 0.0});
      return status_of(EventKind::InnovationSingular);
    }
  iwR_.step(innovation_.data(), hph_.data());  // eq. (14)
  iwR_.estimate(R_.data());
  if (cfg_.process_noise_estimate) {           // eq. (13)
    iwV_.step(correction_.data(), zeros_L_.data());
    iwV_.estimate(V_.data());
    for (double& x : V_) x = x / cfg_.sensor_period;
  }
  return 0;
}

// ------------------------------------------------------------------ step 2: the message (FollowerController.message)
void Engine::message(int a, double* q_out, double* qd_out) const {
  const bool q_meas = cfg_.simulation_transmit != Transmit::Estimate;
  const bool qd_meas = cfg_.simulation_transmit == Transmit::Measurement;
  const size_t ua = size_t(a);
  for (int kk = 0; kk < m_; ++kk) {
    q_out[kk] = q_meas ? y_[ua * p_ + kk] : mean_[ua * L_ + kk];
    qd_out[kk] = qd_meas ? y_[ua * p_ + m_ + kk] : mean_[ua * L_ + m_ + kk];
  }
}

const double* Engine::own_q(int a) const {
  return cfg_.simulation_self_signal == SelfSignal::Measurement ? &y_[size_t(a) * p_] : &mean_[size_t(a) * L_];
}
const double* Engine::own_qd(int a) const {
  return cfg_.simulation_self_signal == SelfSignal::Measurement ? &y_[size_t(a) * p_ + m_]
                                                                 : &mean_[size_t(a) * L_ + m_];
}

// ------------------------------------------------------------------ the faults that act on the state
void Engine::hold_stuck(long k) {
  if (cfg_.faults_stuck_start.empty()) return;
  for (int a = 0; a < n_; ++a)
    for (int kk = 0; kk < m_; ++kk) {
      const size_t i = size_t(a) * m_ + kk;
      const double s = cfg_.faults_stuck_start[i];
      if (s < 0) continue;
      if (double(k) == s) stuck_y_[i] = y_[size_t(a) * p_ + kk];
      else if (double(k) > s) y_[size_t(a) * p_ + kk] = stuck_y_[i];
    }
}

void Engine::lie(long k, const double* lies) {
  std::copy(R_.begin(), R_.end(), msg_R_.begin());
  if (lies == nullptr) return;
  const size_t m = size_t(m_);
  for (int a = 0; a < n_; ++a) {
    const double* lk = lies + (size_t(k) * size_t(n_) + size_t(a)) * 2 * m;
    for (size_t kk = 0; kk < m; ++kk) {
      const size_t i = size_t(a) * m + kk;
      const double s = cfg_.faults_lie_start[i];
      if (s < 0 || double(k) < s) continue;
      const bool fixed = cfg_.faults_lie_fixed[i] == 1.0;
      msg_q_[i] = fixed ? lk[kk] : q_[i] + lk[kk];
      msg_qd_[i] = fixed ? lk[m + kk] : v_[i] + lk[m + kk];
      msg_R_[size_t(a) * size_t(p_) + kk] = cfg_.faults_lie_noise_level[i];
    }
  }
}

// ------------------------------------------------------------------ step 3: selection, law, torque, prediction
void Engine::remember(const double* heard_q, const double* heard_qd, const double* heard_qdd, const double* own_q,
                      const double* own_qd, const double* own_qdd) {
  if (cfg_.selection_kind == SelectionKind::Consistency)
    cons_.remember(cfg_.sensor_period, heard_q, heard_qd, heard_qdd, own_q, own_qd, own_qdd);
}

void Engine::select(int a, const double* nl, int stride, const double* heard_q, int phase) {
  const auto& hears = topo_.cols_any[size_t(a)];
  if (cfg_.selection_kind == SelectionKind::Huber) {
    if (huber_weights(cfg_.selection_c, m_, heard_q, own_q(a), nl, stride, &R_[size_t(a) * p_], hears.data(),
                      int(hears.size()), &omega_[size_t(a) * n_net_ * m_]))
      omega_dirty_ = true;
    return;
  }
  if (cfg_.selection_kind == SelectionKind::Consistency) {
    const double* xi = cfg_.selection_xi.empty() ? nullptr : cfg_.selection_xi.data();
    if (consistency_weights(cons_, a, cfg_.selection_high, cfg_.selection_low, xi, m_, nl, stride, hears.data(),
                            int(hears.size()), &omega_[size_t(a) * n_net_ * m_]))
      omega_dirty_ = true;
    return;
  }
  if (cfg_.selection_kind == SelectionKind::WMSR) {
    const auto& now = topo_.cols[size_t(phase)][size_t(a)];
    if (wmsr_weights(cfg_.selection_f, m_, heard_q, own_q(a), now.data(), int(now.size()), hears.data(),
                     int(hears.size()), &omega_[size_t(a) * n_net_ * m_]))
      omega_dirty_ = true;
    return;
  }
  const double* readmit = cfg_.selection_readmit.empty() ? nullptr : cfg_.selection_readmit.data();
  if (select_weights(cfg_.selection_kind, cfg_.selection_xi.data(), readmit, m_, nl, stride, hears.data(), int(hears.size()),
                     &omega_[size_t(a) * n_net_ * m_]))
    omega_dirty_ = true;
}

bool Engine::control(int a, int slot, int phase, const double* heard_q, const double* heard_qd,
                     const double* heard_qdd, const double* lead, double t) {
  const size_t ua = size_t(a);
  const auto& cols = topo_.cols[size_t(phase)][ua];
  LawInputs in{topo_.row(phase, a), cols.data(), int(cols.size()), &omega_[ua * n_net_ * m_], heard_q, heard_qd,
               heard_qdd, own_q(a), own_qd(a), &qdd_var_[ua * m_], topo_.b[ua], lead, cfg_.controller_alpha[ua],
               cfg_.controller_beta[ua], cfg_.controller_kappa[ua]};
  double* acc = &acc_[ua * m_];
  ntsm_law(law_, m_, in, acc, &s_now_[ua * m_]);
  dyn::rnea(datas_[size_t(slot)], in.q, in.qd, acc, &tau_[ua * m_]);  // NTSM.torque
  return predict(a, slot, t);
}

void Engine::plant(int a, int slot) {
  dyn::Data& d = plant_model_ ? plant_datas_[size_t(slot)] : datas_[size_t(slot)];
  const size_t ua = size_t(a);
  const double* applied = cfg_.torque_delay() ? &tau_applied_[ua * m_] : &tau_[ua * m_];
  with_size(m_, [&](auto M) {
    plant_step<decltype(M)::value>(plant_, d, work(slot), &q_[ua * m_], &v_[ua * m_], applied, m_);
  });
}

void Engine::received_selection(int s, double* out, double* isolated) const {
  const double* A = &topo_.adj[size_t(s) * n_ * n_net_];
  for (int j = 0; j < n_net_; ++j) {
    const std::vector<int>& hear = topo_.rows[size_t(s)][size_t(j)];  // the nonzero A_ij, in index order
    double deg = 0.0, listeners = 0.0;
    auto sound = [&](int i) { return A[size_t(i) * n_net_ + j] > 0 && !faulty(i); };
    for (int i : hear) {
      deg += A[size_t(i) * n_net_ + j];
      if (sound(i)) listeners += 1.0;
    }
    for (int kk = 0; kk < m_; ++kk) {
      double sum = 0.0, zero = 0.0;
      for (int i : hear) {
        const double om = omega_[(size_t(i) * n_net_ + j) * m_ + kk];
        sum += A[size_t(i) * n_net_ + j] * om;
        if (sound(i) && om == 0.0) zero += 1.0;
      }
      out[size_t(j) * m_ + kk] = deg > 0 ? sum / std::max(deg, 1e-300) : 1.0;
      if (isolated) isolated[size_t(j) * m_ + kk] = listeners > 0 ? zero / listeners : 0.0;
    }
  }
}

// ------------------------------------------------------------------ Assumption 2 (graph.CutLog)
// Whenever the held weights or the topology phase change: per joint, the followers that no path from
// the leader reaches (j -> i when A_ij Omega_ij > 0, leader -> i when b_i > 0).  A change of that set
// is logged as (step, joint, the followers cut off (1-based), empty when all are reached again).
void Engine::check_cuts(long k_now, int ph) {
  if (n_ != n_net_) return;  // only a whole network can be searched
  if (ph == phase_checked_ && !omega_dirty_) return;
  phase_checked_ = ph;
  omega_dirty_ = false;
  const size_t n = size_t(n_);
  if (cut_state_.empty()) cut_state_.assign(size_t(m_) * n, 0);
  reached_.resize(n);
  queue_.resize(n);
  const double* A = &topo_.adj[size_t(ph) * n * n];
  for (int kk = 0; kk < m_; ++kk) {
    std::fill(reached_.begin(), reached_.end(), 0);
    size_t head = 0, tail = 0;
    for (size_t i = 0; i < n; ++i)
      if (topo_.b[i] > 0.0) { reached_[i] = 1; queue_[tail++] = int(i); }
    while (head < tail) {
      const int j = queue_[head++];
      for (int i : topo_.rows[size_t(ph)][size_t(j)])
        if (!reached_[size_t(i)] && A[size_t(i) * n + j] * omega_[(size_t(i) * n + j) * m_ + kk] > 0.0) {
          reached_[size_t(i)] = 1;
          queue_[tail++] = i;
        }
    }
    bool changed = false;
    for (size_t i = 0; i < n; ++i) {
      const char off = reached_[i] ? 0 : 1;
      changed = changed || off != cut_state_[size_t(kk) * n + i];
      cut_state_[size_t(kk) * n + i] = off;
    }
    if (changed) {
      Cut cut{k_now, kk + 1, {}};
      for (size_t i = 0; i < n; ++i)
        if (cut_state_[size_t(kk) * n + i]) cut.agents.push_back(int(i) + 1);
      cuts_.push_back(std::move(cut));
    }
  }
}

// ------------------------------------------------------------------ a chunk of steps (Scenario._run)
std::pair<int, long> Engine::run(long k1, bool last, int dec, const double* zs, const double* w, const double* lead,
                                 const Record& rec, const double* lies) {
  const size_t n = size_t(n_), m = size_t(m_), L = size_t(L_), p = size_t(p_);
  const long start_k = k_;
  const double h = cfg_.sensor_period;
  const int delay = cfg_.heard_delay();
  for (; k_ <= k1; ++k_) {
    const double t = double(k_) * h;
    // 1: the filter update with y_k, then the noise estimates (FollowerEstimator.update)
    if (k_ > 0) {
      const int status = observe(t);
      if (status) return {status, k_ - start_k};
    }
    std::copy(mean_.begin(), mean_.end(), posterior_.begin());  // what LocalGroup.estimate() reports
    // 2: the messages (FollowerController.message); q̈̂ is copied: the parallel loop below overwrites
    // qdd_hat while other agents' laws read it
    for (int a = 0; a < n_; ++a) message(a, &msg_q_[size_t(a) * m], &msg_qd_[size_t(a) * m]);
    std::copy(qdd_hat_.begin(), qdd_hat_.end(), msg_qdd_.begin());
    if (!own_q_.empty()) {  // the messages as sent, for the consistency test's own streams
      std::copy(msg_q_.begin(), msg_q_.begin() + long(n * m), own_q_.begin());
      std::copy(msg_qd_.begin(), msg_qd_.begin() + long(n * m), own_qd_.begin());
    }
    // the messages the neighbours act on: these, or those of step max(k - d, 0) (Scenario._run's `sent`)
    const double* sent_noise = R_.data();
    if (!msg_R_.empty()) {  // what the byzantine agents send instead
      lie(k_, lies);
      sent_noise = msg_R_.data();
    }
    const double *heard_q = msg_q_.data(), *heard_qd = msg_qd_.data(), *heard_qdd = msg_qdd_.data(),
                 *heard_R = sent_noise;
    if (delay > 0) {
      const size_t slots = size_t(delay) + 1;
      if (sent_q_.size() != slots * n * m) {
        sent_q_.assign(slots * n * m, 0.0); sent_qd_ = sent_q_; sent_qdd_ = sent_q_;
        sent_R_.assign(slots * n * p, 0.0);
      }
      const size_t put = size_t(k_) % slots, get = size_t(k_ >= delay ? k_ - delay : 0) % slots;
      std::copy(msg_q_.begin(), msg_q_.end(), sent_q_.begin() + long(put * n * m));
      std::copy(msg_qd_.begin(), msg_qd_.end(), sent_qd_.begin() + long(put * n * m));
      std::copy(qdd_hat_.begin(), qdd_hat_.end(), sent_qdd_.begin() + long(put * n * m));
      std::copy(sent_noise, sent_noise + n * p, sent_R_.begin() + long(put * n * p));
      heard_q = &sent_q_[get * n * m]; heard_qd = &sent_qd_[get * n * m]; heard_qdd = &sent_qdd_[get * n * m];
      heard_R = &sent_R_[get * n * p];
    }
    // 3: selection (held for T_ns), then per agent in one parallel region: the law, the torque, the
    // filter's prediction to t + h and the plant over [t, t + h].  Each agent's law reads only this
    // step's messages (copies made above) and its own row of Omega; q, qd are recorded before the
    // plants move.
    const int ph = topo_.phase_at(t);
    remember(heard_q, heard_qd, heard_qdd, own_q_.data(), own_qd_.data(), msg_qdd_.data());
    if (selection_due(k_))
      for (int i = 0; i < n_; ++i) select(i, heard_R, p_, heard_q, ph);
    if (selection_due(k_) || k_ == 0 || ph != topo_.phase_at(double(k_ - 1) * h)) check_cuts(k_, ph);
    const double* ld = lead + size_t(k_) * 3 * m;
    const bool record = k_ % dec == 0;
    const bool final_step = k_ == k1 && last;
    const size_t off = size_t(k_ / dec) * n * m;
    if (record)
      for (size_t i = 0; i < n * m; ++i) {
        rec.q[off + i] = q_[i];
        rec.qd[off + i] = v_[i];
      }
    std::fill(ok_.begin(), ok_.end(), 1);
    const bool jacobi = cfg_.torque_delay();
    for_agents([&](int a, int slot) {
      ok_[size_t(a)] = control(a, slot, ph, heard_q, heard_qd, heard_qdd, ld, t) ? 1 : 0;
      if (!final_step) plant(a, slot);
      if (jacobi) std::copy(&tau_[size_t(a) * m], &tau_[size_t(a) * m] + m, &tau_applied_[size_t(a) * m]);
    });
    int fail = -1;
    for (int a = 0; a < n_; ++a)
      if (!ok_[size_t(a)]) { fail = a; break; }
    if (record) {
      for (size_t a = 0; a < n; ++a)
        for (size_t kk = 0; kk < m; ++kk) {
          rec.tau[off + a * m + kk] = tau_[a * m + kk];
          rec.noise_level[off + a * m + kk] = R_[a * p + kk];
          rec.q_hat[off + a * m + kk] = posterior_[a * L + kk];
          rec.qd_hat[off + a * m + kk] = posterior_[a * L + m + kk];
          rec.s[off + a * m + kk] = s_now_[a * m + kk];
        }
      received_selection(ph, rec.selection + off, rec.isolated + off);
      if (rec.links != nullptr) {  // scenario.link_weights: the joints' mean where i hears j, else NaN
        double* lk = rec.links + size_t(k_ / dec) * n * size_t(n_net_);
        for (size_t i = 0; i < n; ++i)
          for (int j = 0; j < n_net_; ++j) {
            const double* om = &omega_[(i * size_t(n_net_) + size_t(j)) * m];
            double total = om[0];
            for (size_t kk = 1; kk < m; ++kk) total = total + om[kk];
            lk[i * size_t(n_net_) + size_t(j)] =
                topo_.at(ph, int(i), j) > 0 ? total / double(m) : std::numeric_limits<double>::quiet_NaN();
          }
      }
    }
    if (fail >= 0) {
      events_.push({EventKind::CovarianceNotFinite, fail, t, 0.0});
      return {status_of(EventKind::CovarianceNotFinite), k_ - start_k};
    }
    if (final_step) {
      ++k_;
      break;
    }
    if (w != nullptr)
      for (int a = 0; a < n_; ++a)
        add_process_noise(&q_[size_t(a) * m], &v_[size_t(a) * m], w + (size_t(k_) * n + size_t(a)) * L, m_);
    if (!state_finite(q_.data(), v_.data(), tau_.data(), n_ * m_)) {
      events_.push({EventKind::PlantNotFinite, -1, t + h, 0.0});
      ++k_;
      return {status_of(EventKind::PlantNotFinite), k_ - start_k};
    }
    // y_{k+1} = [q, qd][:p] + noise (Scenario._run.measure)
    const double* zk = zs + size_t(k_ + 1) * n * p;
    for (int a = 0; a < n_; ++a)
      measure(&q_[size_t(a) * m], &v_[size_t(a) * m], zk + size_t(a) * p, &y_[size_t(a) * p], m_, p_,
              cfg_.noise_quantum);
    hold_stuck(k_ + 1);
  }
  return {0, k_ - start_k};
}

int Engine::filter_steps(const double* ys, long steps) {
  const double h = cfg_.sensor_period;
  for (long s = 0; s < steps; ++s) {
    const double t = double(k_ + 1) * h;
    for (int a = 0; a < n_; ++a)
      if (!predict(a, 0, double(k_) * h)) {
        events_.push({EventKind::CovarianceNotFinite, a, t, 0.0});
        return status_of(EventKind::CovarianceNotFinite);
      }
    std::copy(ys + size_t(s) * n_ * p_, ys + size_t(s + 1) * n_ * p_, y_.begin());
    if (const int st = observe(t)) return st;
    ++k_;
  }
  return 0;
}

// ------------------------------------------------------------------ state
std::vector<double>* Engine::array(const std::string& name) {
  std::vector<double>* out = nullptr;
  state_fields([&](const char* nm, auto& x) {
    if constexpr (std::is_same_v<std::decay_t<decltype(x)>, std::vector<double>>)
      if (name == nm) out = &x;
  });
  return out;
}

std::string Engine::invariant_problem() const {
  const size_t n = size_t(n_), m = size_t(m_), L = size_t(L_), p = size_t(p_);
  auto sized = [](const std::vector<double>& v, size_t count) { return v.size() == count; };
  if (!(sized(q_, n * m) && sized(v_, n * m) && sized(mean_, n * L) && sized(cov_, n * L * L) &&
        sized(qdd_hat_, n * m) && sized(qdd_var_, n * m) && sized(R_, n * p) && sized(V_, n * L) &&
        sized(omega_, n * size_t(n_net_) * m) && sized(tau_, n * m) && sized(y_, n * p)))
    return "the size of a state array";
  if (!(k_ >= 0 && k_ <= 9000000000000000L)) return "the engine's step count";
  for (const IW* iw : {&iwR_, &iwV_}) {
    const char* why = iw->invariant_problem();
    if (*why) return why;
    if (iw->n && !(sized(iw->scale, size_t(iw->n) * iw->d) && sized(iw->bias, size_t(iw->n) * iw->d) &&
                   iw->shape.size() == size_t(iw->n) &&
                   iw->ring.size() == (iw->memory == EstimatorKind::Window ? size_t(iw->N) * iw->n * iw->d : 0) &&
                   iw->ring_bias.size() == iw->ring.size()))
      return "the size of an inverse-Wishart state array";
  }
  if (cfg_.selection_kind == SelectionKind::Consistency) {
    const Innovations &hd = cons_.heard, &ow = cons_.own;
    if (!(hd.W == cfg_.selection_window && ow.W == hd.W && hd.k == n_net_ && ow.k == n_ && hd.m == m_ &&
          ow.m == m_ && hd.sized() && ow.sized()))
      return "the size of the consistency test's state";
    if (!(cons_.count >= -1 && cons_.count <= 9000000000000000L)) return "the consistency test's count";
  }
  return "";
}

}  // namespace noisesel
