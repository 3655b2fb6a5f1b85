// One FMU instance (fmu.hpp): loading its resources, its variables and parameters, its modes and steps.
#include <cmath>
#include <set>
#include <type_traits>

#include "fmu.hpp"

namespace nsfmu {

void Instance::log(Status st, const std::string& msg_) const {
  if (!logger || !(logging || st != kOK)) return;
  logger(st, st == kOK ? "logAll" : st == kWarning ? "logStatusWarning" : "logStatusError", msg_);
}

Status Instance::fail(const std::string& why) {
  failure = why;
  mode = Mode::Failed;
  log(kError, why);
  return kError;
}

Status Instance::error(const std::string& why) {
  log(kError, why);
  return kError;
}

void Instance::load(const std::string& resources_) {
  resources = resources_;
  if (is_file(resources + "/leader.txt")) {  // no robot model: the core's sinusoid
    exported = read_settings(resources + "/leader.txt");
    engine_cfg = read_engine_config(resources + "/engine.txt");
    part = make_leader(exported, engine_cfg);
  } else {
    model = noisesel::dyn::Model::from_text(read_file(resources + "/model.txt"));
    engine_cfg = read_engine_config(resources + "/engine.txt");
    if (is_file(resources + "/plant.txt")) {
      exported = read_settings(resources + "/plant.txt");
      part = make_plant(model, exported, engine_cfg);
    } else {
      exported = read_settings(resources + "/follower.txt");
      load_follower();
      return;
    }
  }
  h = engine_cfg.sensor_period;  // the engine's (engine.txt)
  if (!(std::isfinite(h) && h > 0)) throw std::runtime_error(exported.file + ": h must be positive");
  for (const auto& v : exported.vars) {
    auto g = part->arrays.find(v.group);
    if (g == part->arrays.end() || v.offset < 0 || v.offset >= int(g->second.size()))
      throw std::runtime_error(exported.file + ": variable " + std::to_string(v.vr) + " of group " + v.group +
                               " is out of range");
    reals[v.vr] = {&g->second, v.offset};
  }
  if (!exported.params.empty()) throw std::runtime_error(exported.file + ": a plant or leader has no parameters");
}

bool Instance::is_input(const std::vector<double>* arr) const {
  return part ? part->is_input(arr) : arr == &y || arr == &lead || arr == &nbr;
}

std::string Instance::vr_name(unsigned vr) const {
  for (const auto& pr : exported.params)
    if (pr.vr == vr) return pr.name;
  for (const auto& v : exported.vars)
    if (v.vr == vr) return v.name;
  return "value reference " + std::to_string(vr);
}

std::string Instance::input_name(const std::vector<double>* arr, int offset, unsigned vr) const {
  if (part) return vr_name(vr);
  if (arr == &y) return "y[" + std::to_string(offset + 1) + "]";
  if (arr == &lead) return lead_name(offset);
  return nbr_name(offset);
}


Status Instance::configure() {
  if (part) {
    k = 0;
    mode = Mode::Stepping;
    return kOK;
  }
  noisesel::EngineConfig cfg = engine_cfg;
  for (size_t i = 0; i < exported.params.size(); ++i) {
    const auto& pr = exported.params[i];
    if (par[i] == pr.start) continue;  // engine.txt already holds the start values
    const std::string why = cfg.set_value(pr.key, pr.index, par[i]);
    if (!why.empty()) return fail("parameter " + pr.name + " = " + precise(par[i]) + ": " + pr.key + " " + why);
  }
  const auto problems = cfg.problems(m);
  if (!problems.empty()) {  // name the parameters that set the keys at fault
    std::string text;
    for (const auto& pb : problems) {
      std::string who;  // the parameters tuned away from their start that set the key at fault
      for (size_t i = 0; i < exported.params.size(); ++i)
        if (exported.params[i].key == pb.key && par[i] != exported.params[i].start)
          who += std::string(who.empty() ? "parameter " : ", ") + exported.params[i].name + " = " + precise(par[i]);
      text += (text.empty() ? "" : "; ") + (who.empty() ? pb.key : who) + ": " + pb.message;
    }
    return fail("the parameters do not make a controller: " + text);
  }
  try {
    eng = std::make_unique<Engine>(model, cfg);
  } catch (const std::exception& ex) {
    return fail(std::string("the parameters do not make a controller: ") + ex.what());
  }
  k = 0;
  observed = acted = obs_taken = act_taken = false;
  before_observe.parts.clear();
  before_act.parts.clear();
  mode = Mode::Stepping;
  return kOK;
}

Status Instance::do_step(double t, double dt) {
  if (mode == Mode::Failed) return error("the instance failed (" + failure + "); call " + api + "Reset");
  if (mode == Mode::Terminated) return error(api + "DoStep after " + api + "Terminate");
  if (mode != Mode::Stepping) return error(api + "DoStep before " + api + "ExitInitializationMode");
  // a whole number of sensor periods: the controller samples every h, with the inputs held between
  const double ratio = dt / h;
  const double steps = std::round(ratio);
  if (!(steps >= 1 && std::fabs(ratio - steps) <= 1e-9 * steps))
    return error("the communication step must be a whole multiple of the sensor period h = " + precise(h) +
                 " s, got " + precise(dt));
  if (steps > double(kMaxStepsPerCall))
    return error("the communication step " + precise(dt) + " s is " + precise(steps) + " sensor periods; one " +
                 api + "DoStep takes at most " + std::to_string(kMaxStepsPerCall) + " (docs/fmu.md)");
  if (!(std::fabs(t - now()) <= 1e-6 * h))
    return error(api + "DoStep from t = " + std::to_string(t) + " s, but the FMU is at t = " + std::to_string(now()) +
                 " s");
  for (long i = 0; i < long(steps); ++i) {
    if (part) {
      const std::string why = part->step(k, now());
      if (!why.empty()) return fail(why);
    } else {
      if (!acted && !act()) return kError;
      observed = acted = obs_taken = act_taken = false;
    }
    k += 1;
  }
  return kOK;
}

Status Instance::reset() {
  mode = Mode::Instantiated;
  failure.clear();
  eng.reset();
  k = 0;
  t0 = 0.0;
  observed = acted = obs_taken = act_taken = false;
  before_observe.parts.clear();
  before_act.parts.clear();
  if (part) {
    part->origin = 0;
    part->restart();
  }
  for (size_t i = 0; i < exported.params.size(); ++i) par[i] = exported.params[i].start;
  for (auto* a : {&y, &lead, &nbr, &tau, &msg, &est}) std::fill(a->begin(), a->end(), 0.0);
  std::fill(sel.begin(), sel.end(), 1.0);
  return kOK;
}

}  // namespace nsfmu
