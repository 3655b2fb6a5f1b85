// The follower FMU (fmu.hpp): one agent's controller as the core's Engine with one local agent.
#include <algorithm>
#include <cmath>
#include <set>

#include "fmu.hpp"

namespace nsfmu {

namespace {
constexpr int kSignals = 4;  // a message: q, qd, qdd_hat, noise_level (noisesel/signals.py MESSAGE)
}

void Instance::load_follower() {
  feedthrough = exported.whole("io.feedthrough", 0, 1) > 0;
  m = model->nv();
  if (exported.whole("m", 1, 64) != m) throw std::runtime_error("model.txt and follower.txt disagree on the joints");
  if (engine_cfg.n != 1) throw std::runtime_error("engine.txt: a follower FMU runs one local agent (n = 1)");
  engine_cfg.validate(m);  // every problem of the exported settings, before anything steps
  p = engine_cfg.p(m);
  n_net = engine_cfg.n_net;
  h = engine_cfg.sensor_period;
  agent = int(exported.whole("agent", 1, n_net));
  std::set<int> seen;
  for (double j : exported.at("neighbors")) {
    if (!(j == std::floor(j) && j >= 1 && j <= n_net && int(j) != agent) || !seen.insert(int(j)).second)
      throw std::runtime_error("follower.txt: neighbour " + precise(j) + " is not another agent of the " +
                               std::to_string(n_net));
    neighbors.push_back(int(j));
  }
  const size_t nb = neighbors.size(), um = size_t(m);
  y.assign(size_t(p), 0.0); lead.assign(3 * um, 0.0); nbr.assign(nb * kSignals * um, 0.0); tau.assign(um, 0.0);
  msg.assign(kSignals * um, 0.0); est.assign(2 * um, 0.0); sel.assign(nb * um, 1.0);
  ib_q.assign(size_t(n_net) * um, 0.0); ib_qd = ib_q; ib_qdd = ib_q; ib_nl = ib_q;
  std::map<std::string, std::vector<double>*> groups = {{"y", &y}, {"leader", &lead}, {"nbr", &nbr}, {"tau", &tau},
                                                        {"msg", &msg}, {"est", &est}, {"sel", &sel}};
  for (const auto& v : exported.vars) {
    auto g = groups.find(v.group);
    if (g == groups.end() || v.offset < 0 || v.offset >= int(g->second->size()))
      throw std::runtime_error("follower.txt: variable " + std::to_string(v.vr) + " of group " + v.group +
                               " is out of range");
    reals[v.vr] = {g->second, v.offset};
  }
  par.clear();
  const auto keys = [] {
    std::set<std::string> out;
    noisesel::EngineConfig c;
    noisesel::EngineConfig::visit(c, [&](const char* key, auto&, const char*) { out.insert(key); });
    return out;
  }();
  for (size_t i = 0; i < exported.params.size(); ++i) {
    const auto& pr = exported.params[i];
    if (!keys.count(pr.key))
      throw std::runtime_error("follower.txt: parameter " + pr.name + " sets '" + pr.key + "', which is not a "
                               "setting of the engine");
    par.push_back(pr.start);
    param_of[pr.vr] = int(i);
  }
}

// Without feedthrough, message.* and estimate.* are calculated in initialization mode (the filter's
// start at the y set then, with the parameters set then): a provisional engine, which
// exitInitializationMode builds again.
bool Instance::initial_observe() {
  if (configure() != kOK) return false;
  mode = Mode::Initialization;
  return observe();
}

void Instance::report_events() {
  for (const auto& ev : eng->events().list())
    if (ev.kind == noisesel::EventKind::CovarianceRepaired)
      log(kWarning, "follower " + std::to_string(agent) + ": filter covariance lost positive-definiteness at t=" +
                           std::to_string(ev.t) + " s (smallest eigenvalue " + std::to_string(ev.value) +
                           "); repaired by eigenvalue flooring");
  eng->events().clear();
}

// the update with y_k, and the message (FollowerController.observe + message)
bool Instance::observe() {
  if (obs_taken) before_observe.give(*eng);  // y was set again: redo the point from its start
  else before_observe.take(*eng);
  obs_taken = true;
  acted = act_taken = false;
  for (int i = 0; i < p; ++i)
    if (!std::isfinite(y[size_t(i)])) {
      fail("input y[" + std::to_string(i + 1) + "] is not finite");
      return false;
    }
  if (k == 0) {
    eng->start_filters(y.data());
  } else {
    std::copy(y.begin(), y.end(), eng->y().begin());
    const int status = eng->observe(now());
    if (status) {
      report_events();
      fail("follower " + std::to_string(agent) + ": " +
           (status == int(noisesel::EventKind::InnovationSingular) ? "innovation covariance is singular"
                                                                    : "filter prior covariance is not finite") +
           " at t=" + std::to_string(now()) + " s");
      return false;
    }
  }
  report_events();
  const size_t um = size_t(m);
  eng->message(0, &msg[0], &msg[um]);
  for (size_t kk = 0; kk < um; ++kk) {
    msg[2 * um + kk] = eng->qdd_hat()[kk];
    msg[3 * um + kk] = eng->R()[kk];  // the noise level: R's position channels
    est[kk] = eng->mean()[kk];
    est[um + kk] = eng->mean()[um + kk];
  }
  observed = true;
  return true;
}

// selection, law, torque and the filter's prediction to t_k+1 (FollowerController.act)
bool Instance::act() {
  if (!observed && !observe()) return false;
  if (act_taken) before_act.give(*eng);  // an input changed: redo the control step
  else before_act.take(*eng);
  act_taken = true;
  for (size_t i = 0; i < lead.size(); ++i)
    if (!std::isfinite(lead[i])) {
      fail("input " + lead_name(int(i)) + " is not finite");
      return false;
    }
  for (size_t i = 0; i < nbr.size(); ++i)
    if (!std::isfinite(nbr[i])) {
      fail("input " + nbr_name(int(i)) + " is not finite");
      return false;
    }
  const size_t um = size_t(m);
  for (auto* ib : {&ib_q, &ib_qd, &ib_qdd, &ib_nl}) std::fill(ib->begin(), ib->end(), 0.0);
  auto put = [&](int j, const double* src) {  // a message (4 signals x m) into inbox row j
    for (size_t kk = 0; kk < um; ++kk) {
      ib_q[size_t(j) * um + kk] = src[kk];
      ib_qd[size_t(j) * um + kk] = src[um + kk];
      ib_qdd[size_t(j) * um + kk] = src[2 * um + kk];
      ib_nl[size_t(j) * um + kk] = src[3 * um + kk];
    }
  };
  put(agent - 1, msg.data());
  for (size_t r = 0; r < neighbors.size(); ++r) put(neighbors[r] - 1, &nbr[r * kSignals * um]);
  Engine& e = *eng;
  const double t = now();
  const int ph = e.topology().phase_at(t);
  e.remember(ib_q.data(), ib_qd.data(), ib_qdd.data(), msg.data(), msg.data() + um, msg.data() + 2 * um);
  if (e.selection_due(k)) e.select(0, ib_nl.data(), m, ib_q.data(), ph);
  const bool ok = e.control(0, 0, ph, ib_q.data(), ib_qd.data(), ib_qdd.data(), lead.data(), t);
  report_events();
  if (!ok) {
    fail("follower " + std::to_string(agent) + ": filter covariance is not finite at t=" + std::to_string(t) + " s");
    return false;
  }
  std::copy(e.tau().begin(), e.tau().begin() + long(um), tau.begin());
  for (size_t r = 0; r < neighbors.size(); ++r)
    for (size_t kk = 0; kk < um; ++kk) sel[r * um + kk] = e.omega()[size_t(neighbors[r] - 1) * um + kk];
  acted = true;
  return true;
}

std::string Instance::lead_name(int i) const {
  static const char* f[] = {"q", "qd", "qdd"};
  return std::string("leader.") + f[i / m] + "[" + std::to_string(i % m + 1) + "]";
}

std::string Instance::nbr_name(int i) const {
  static const char* f[] = {"q", "qd", "qdd_hat", "noise_level"};
  const int r = i / (kSignals * m), sg = (i / m) % kSignals;
  return "neighbor" + std::to_string(neighbors[size_t(r)]) + "." + f[sg] + "[" + std::to_string(i % m + 1) + "]";
}

}  // namespace nsfmu
