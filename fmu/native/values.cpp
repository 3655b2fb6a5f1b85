// What the FMI 2 and FMI 3 entry points share (fmu.hpp): instantiation, the experiment's start, values
// by scalar value reference, saved states, and the guard that keeps C++ exceptions out of the C API.
// fmi2.cpp and fmi3.cpp only map their calls and types onto these.
#include <cmath>
#include <cstring>

#include "fmu.hpp"

namespace nsfmu {

Status guard_failure(void* c, const char* where) {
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
  return kError;
}

Instance* instantiate(const char* instance_name, const char* token, const char* resources, bool uri,
                      const std::string& api, std::function<void(Status, const char*, const std::string&)> logger,
                      bool logging) {
  try {
    auto inst = std::make_unique<Instance>();
    inst->name = instance_name ? instance_name : "";
    inst->api = api;
    inst->logger = std::move(logger);
    inst->logging = logging;
    try {
      if (!resources || !*resources) throw std::runtime_error("no resource location was given");
      std::string path = uri ? path_from_uri(resources) : std::string(resources);
      while (path.size() > 1 && path.back() == '/') path.pop_back();
      inst->load(path);
    } catch (const std::exception& ex) {
      inst->log(kError, std::string("cannot load the FMU's resources: ") + ex.what());
      return nullptr;
    }
    if (token && inst->exported.guid != token) {
      inst->log(kError, "GUID mismatch: the model description says " + std::string(token) +
                            ", the resources were exported as " + inst->exported.guid);
      return nullptr;
    }
    for (const auto& a : inst->exported.arrays) {  // FMI 3: every array is made of declared scalars
      for (int j = 0; j < a.count; ++j) {
        const unsigned vr = a.first + unsigned(j);
        if (!inst->reals.count(vr) && !inst->param_of.count(vr)) {
          inst->log(kError, "cannot load the FMU's resources: array " + a.name + " names scalar " +
                                std::to_string(vr) + ", which is not declared");
          return nullptr;
        }
      }
      inst->array_of[a.vr] = {a.first, a.count};
    }
    // FMI 3: the dimensions are the model's (a part's from its arrays, a follower's from its engine)
    auto size_of = [&](const char* group) -> double {
      if (!inst->part) return -1.0;
      auto it = inst->part->arrays.find(group);
      return it == inst->part->arrays.end() ? -1.0 : double(it->second.size());
    };
    for (const auto& d : inst->exported.structurals) {
      const double have = d.name == "m" ? (inst->part ? size_of("q") : double(inst->m))
                          : d.name == "p" ? (inst->part ? size_of("y") : double(inst->p)) : -1.0;
      if (have != d.value) {
        inst->log(kError, "cannot load the FMU's resources: structural parameter " + d.name + " = " +
                              precise(d.value) + (have < 0 ? " is not a dimension of this FMU"
                                                           : ", but the FMU's model has " + precise(have)));
        return nullptr;
      }
    }
    return inst.release();
  } catch (...) {
    return nullptr;
  }
}

namespace {

// the parameter behind value reference vr of the given type, or null
const PartSettings::Param* parameter(Instance& s, unsigned vr, bool integer, size_t* index) {
  auto pt = s.param_of.find(vr);
  if (pt == s.param_of.end() || s.exported.params[size_t(pt->second)].integer != integer) return nullptr;
  *index = size_t(pt->second);
  return &s.exported.params[*index];
}

bool initializing(const Instance& s) { return s.mode == Mode::Instantiated || s.mode == Mode::Initialization; }

}  // namespace

Status unsupported(Instance& s, const std::string& what) {
  s.log(kError, what + " is not supported by this co-simulation FMU");
  return kError;
}

Status Instance::setup(double start_time) {
  if (mode != Mode::Instantiated) return error("the experiment's start is set only once, before initialization");
  if (!std::isfinite(start_time)) return error("the start time is not finite");
  if (part) {  // a plant or leader starts at a whole step of its streams and reference
    const double k0 = std::nearbyint(start_time / h);
    if (k0 < 0 || k0 > 9e15 || std::fabs(k0 * h - start_time) > 1e-6 * h)
      return error("the start time " + precise(start_time) + " s is not a whole number of sensor periods h = " +
                   precise(h) + " s at or after 0");
    part->origin = long(k0);
    part->restart();
  }
  t0 = start_time;
  return kOK;
}

Status Instance::get_reals(const unsigned* vr, size_t nvr, double* value) {
  if (nvr && (!vr || !value)) return error(api + "GetReal: null arrays");
  bool need_obs = false, need_act = false;
  for (size_t i = 0; i < nvr; ++i) {
    auto it = reals.find(vr[i]);
    if (it == reals.end()) continue;
    const auto* arr = it->second.first;
    need_obs |= arr == &msg || arr == &est;
    need_act |= arr == &tau || arr == &sel;
  }
  if (mode == Mode::Failed && (need_obs || need_act))
    return error("the instance failed (" + failure + "); call " + api + "Reset");
  // Without feedthrough the outputs are those of the last doStep; only before the first one is the
  // message the filter's start at the measurement set then (its torque is still zero).
  if (mode == Mode::Stepping) {
    if (need_act && feedthrough && !acted && !act()) return kError;
    if (need_obs && (feedthrough || k == 0) && !observed && !observe()) return kError;
  } else if (mode == Mode::Initialization && !feedthrough && !part && need_obs && !observed && !initial_observe()) {
    return kError;
  }
  for (size_t i = 0; i < nvr; ++i) {
    auto it = reals.find(vr[i]);
    if (it != reals.end()) {
      value[i] = (*it->second.first)[size_t(it->second.second)];
      continue;
    }
    size_t idx = 0;
    if (!parameter(*this, vr[i], false, &idx))
      return error(api + "GetReal: no Real variable has value reference " + std::to_string(vr[i]));
    value[i] = par[idx];
  }
  return kOK;
}

Status Instance::set_reals(const unsigned* vr, size_t nvr, const double* value) {
  if (nvr && (!vr || !value)) return error(api + "SetReal: null arrays");
  if (mode == Mode::Failed) return error("the instance failed (" + failure + "); call " + api + "Reset");
  for (size_t i = 0; i < nvr; ++i) {
    auto it = reals.find(vr[i]);
    if (it != reals.end()) {
      auto* arr = it->second.first;
      if (!is_input(arr)) return error(api + "SetReal: " + vr_name(vr[i]) + " is an output");
      if (!std::isfinite(value[i]))
        return fail("input " + input_name(arr, it->second.second, vr[i]) + " = " + std::to_string(value[i]) +
                    " is not finite");
      (*arr)[size_t(it->second.second)] = value[i];
      if (arr == &y) observed = acted = false;  // recomputed from the point's start
      else acted = false;
      continue;
    }
    size_t idx = 0;
    const auto* pr = parameter(*this, vr[i], false, &idx);
    if (!pr) return error(api + "SetReal: no Real variable has value reference " + std::to_string(vr[i]));
    if (!initializing(*this)) return error("parameter " + pr->name + " is fixed after initialization");
    if (!std::isfinite(value[i])) return fail("parameter " + pr->name + " is not finite");
    par[idx] = value[i];
    observed = acted = false;  // a provisional start (initial_observe) is made again
  }
  return kOK;
}

Status Instance::get_integers(const unsigned* vr, size_t nvr, long long* value) {
  if (nvr && (!vr || !value)) return error(api + "GetInteger: null arrays");
  for (size_t i = 0; i < nvr; ++i) {
    size_t idx = 0;
    if (!parameter(*this, vr[i], true, &idx))
      return error(api + "GetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
    value[i] = static_cast<long long>(par[idx]);
  }
  return kOK;
}

Status Instance::set_integers(const unsigned* vr, size_t nvr, const long long* value) {
  if (nvr && (!vr || !value)) return error(api + "SetInteger: null arrays");
  for (size_t i = 0; i < nvr; ++i) {
    size_t idx = 0;
    const auto* pr = parameter(*this, vr[i], true, &idx);
    if (!pr) return error(api + "SetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
    if (!initializing(*this)) return error("parameter " + pr->name + " is fixed after initialization");
    par[idx] = double(value[i]);
    observed = acted = false;
  }
  return kOK;
}

Status Instance::save_state(SavedState** state) {
  if (!state) return error(api + "GetFMUState: no state pointer");
  if (part) return error(api + "GetFMUState is not supported by a plant or leader FMU");
  if (!eng) return error(api + "GetFMUState is available after " + api + "ExitInitializationMode");
  if (mode == Mode::Failed) return error("the instance failed (" + failure + "); there is no state to save");
  SavedState* st = *state ? *state : new SavedState();
  *st = save();
  *state = st;
  return kOK;
}

Status Instance::restore_state(const SavedState* state) {
  if (part) return error(api + "SetFMUState is not supported by a plant or leader FMU");
  if (!state) return error(api + "SetFMUState: no state");
  if (!eng && mode == Mode::Instantiated) mode = Mode::Initialization;
  return restore(*state);
}

Status Instance::deserialize_state(const char* buf, size_t size, SavedState** state) {
  if (!state) return error(api + "DeserializeFMUState: no state pointer");
  if (!buf) return error(api + "DeserializeFMUState: no buffer");
  auto st = std::make_unique<SavedState>();
  const std::string why = deserialize(buf, size, *st);
  if (!why.empty()) return error(why);
  if (st->guid != exported.guid) return error("the serialized state belongs to another FMU (GUID " + st->guid + ")");
  delete *state;
  *state = st.release();
  return kOK;
}

Status free_state(SavedState** state) {
  try {
    if (state) {
      delete *state;
      *state = nullptr;
    }
    return kOK;
  } catch (...) {
    return kError;
  }
}

Status Instance::serialized_size(const SavedState* state, size_t* size) {
  if (!state || !size) return error(api + "SerializedFMUStateSize: null arguments");
  *size = serialize(*state).size();
  return kOK;
}

Status Instance::serialize_state(const SavedState* state, char* buf, size_t size) {
  if (!state || !buf) return error(api + "SerializeFMUState: null arguments");
  const auto bytes = serialize(*state);
  if (size < bytes.size())
    return error(api + "SerializeFMUState: the buffer holds " + std::to_string(size) + " bytes, the state needs " +
                 std::to_string(bytes.size()));
  std::memcpy(buf, bytes.data(), bytes.size());
  return kOK;
}

std::string Instance::expand(const unsigned* vr, size_t nvr, size_t nvalues, std::vector<unsigned>& scalars) const {
  scalars.clear();
  if (nvr && !vr) return "null value references";
  for (size_t i = 0; i < nvr; ++i) {
    auto it = array_of.find(vr[i]);
    if (it == array_of.end()) return "no variable of this type has value reference " + std::to_string(vr[i]);
    if (scalars.size() + size_t(it->second.second) > nvalues)
      return "the variables hold more than nValues = " + std::to_string(nvalues) + " values";
    for (int j = 0; j < it->second.second; ++j) scalars.push_back(it->second.first + unsigned(j));
  }
  if (scalars.size() != nvalues)
    return "the variables hold " + std::to_string(scalars.size()) + " values, nValues is " + std::to_string(nvalues);
  return "";
}

}  // namespace nsfmu
