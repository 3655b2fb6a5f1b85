// The FMI 2.0 entry points of the native FMUs (fmu.hpp): each a thin call into its Instance.
#include <cmath>
#include <cstring>

#include "fmu.hpp"

namespace nsfmu {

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

namespace {

// body() with every exception turned into a failed instance and fmi2Error (no C++ exception crosses
// the C API); a null instance is an error too
template <class F>
fmi2Status guarded(fmi2Component c, const char* where, F&& body) {
  try {
    if (!c) return fmi2Error;
    return body(*as_instance(c));
  } catch (...) {
    return guard_failure(c, where);
  }
}

fmi2Status unsupported(Instance& s, const std::string& what) {
  s.log(fmi2Error, what + " is not supported by this co-simulation FMU");
  return fmi2Error;
}

// the parameter behind value reference vr of the given type, or null
const PartSettings::Param* parameter(Instance& s, fmi2ValueReference vr, bool integer, size_t* index) {
  auto pt = s.param_of.find(vr);
  if (pt == s.param_of.end() || s.exported.params[size_t(pt->second)].integer != integer) return nullptr;
  *index = size_t(pt->second);
  return &s.exported.params[*index];
}

bool initializing(const Instance& s) { return s.mode == Mode::Instantiated || s.mode == Mode::Initialization; }

}  // namespace

}  // namespace nsfmu

using namespace nsfmu;

extern "C" {

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t, const fmi2String[]) {
  return guarded(c, "fmi2SetDebugLogging", [&](Instance& s) {
    s.logging = on != fmi2False;
    return fmi2OK;
  });
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions, fmi2Boolean,
                              fmi2Boolean loggingOn) {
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
  try {
    delete as_instance(c);
  } catch (...) {
  }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean, fmi2Real, fmi2Real startTime, fmi2Boolean, fmi2Real) {
  return guarded(c, "fmi2SetupExperiment", [&](Instance& s) {
    if (s.mode != Mode::Instantiated) return s.error("fmi2SetupExperiment is allowed only after fmi2Instantiate");
    if (!std::isfinite(startTime)) return s.error("fmi2SetupExperiment: the start time is not finite");
    if (s.part) {  // a plant or leader starts at a whole step of its streams and reference
      const double steps = startTime / s.h;
      const double k0 = std::nearbyint(steps);
      if (k0 < 0 || k0 > 9e15 || std::fabs(steps - k0) > 1e-9 * std::max(1.0, k0))
        return s.error("fmi2SetupExperiment: the start time " + precise(startTime) + " s is not a whole number "
                       "of sensor periods h = " + precise(s.h) + " s at or after 0");
      s.part->origin = long(k0);
      s.part->restart();
    }
    s.t0 = startTime;
    return fmi2OK;
  });
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  return guarded(c, "fmi2EnterInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Instantiated)
      return s.error("fmi2EnterInitializationMode is allowed only once, after fmi2Instantiate or fmi2Reset");
    s.mode = Mode::Initialization;
    return fmi2OK;
  });
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  return guarded(c, "fmi2ExitInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Initialization) return s.error("fmi2ExitInitializationMode outside initialization mode");
    return s.configure();
  });
}

fmi2Status fmi2Terminate(fmi2Component c) {
  return guarded(c, "fmi2Terminate", [&](Instance& s) {
    s.mode = Mode::Terminated;
    return fmi2OK;
  });
}

fmi2Status fmi2Reset(fmi2Component c) {
  return guarded(c, "fmi2Reset", [&](Instance& s) { return s.reset(); });
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  return guarded(c, "fmi2GetReal", [&](Instance& s) {
    if (nvr && (!vr || !value)) return s.error("fmi2GetReal: null arrays");
    bool need_obs = false, need_act = false;
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s.reals.find(vr[i]);
      if (it == s.reals.end()) continue;
      const auto* arr = it->second.first;
      need_obs |= arr == &s.msg || arr == &s.est;
      need_act |= arr == &s.tau || arr == &s.sel;
    }
    if (s.mode == Mode::Failed && (need_obs || need_act))
      return s.error("the instance failed (" + s.failure + "); call fmi2Reset");
    // Without feedthrough the outputs are those of the last doStep; only before the first one is the
    // message the filter's start at the measurement set then (its torque is still zero).
    if (s.mode == Mode::Stepping) {
      if (need_act && s.feedthrough && !s.acted && !s.act()) return fmi2Error;
      if (need_obs && (s.feedthrough || s.k == 0) && !s.observed && !s.observe()) return fmi2Error;
    } else if (s.mode == Mode::Initialization && !s.feedthrough && !s.part && need_obs && !s.observed &&
               !s.initial_observe()) {
      return fmi2Error;
    }
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s.reals.find(vr[i]);
      if (it != s.reals.end()) {
        value[i] = (*it->second.first)[size_t(it->second.second)];
        continue;
      }
      size_t idx = 0;
      if (!parameter(s, vr[i], false, &idx))
        return s.error("fmi2GetReal: no Real variable has value reference " + std::to_string(vr[i]));
      value[i] = s.par[idx];
    }
    return fmi2OK;
  });
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  return guarded(c, "fmi2SetReal", [&](Instance& s) {
    if (nvr && (!vr || !value)) return s.error("fmi2SetReal: null arrays");
    if (s.mode == Mode::Failed) return s.error("the instance failed (" + s.failure + "); call fmi2Reset");
    for (size_t i = 0; i < nvr; ++i) {
      auto it = s.reals.find(vr[i]);
      if (it != s.reals.end()) {
        auto* arr = it->second.first;
        if (!s.is_input(arr)) return s.error("fmi2SetReal: " + s.vr_name(vr[i]) + " is an output");
        if (!std::isfinite(value[i]))
          return s.fail("input " + s.input_name(arr, it->second.second, vr[i]) + " = " + std::to_string(value[i]) +
                        " is not finite");
        (*arr)[size_t(it->second.second)] = value[i];
        if (arr == &s.y) s.observed = s.acted = false;  // recomputed from the point's start
        else s.acted = false;
        continue;
      }
      size_t idx = 0;
      const auto* pr = parameter(s, vr[i], false, &idx);
      if (!pr) return s.error("fmi2SetReal: no Real variable has value reference " + std::to_string(vr[i]));
      if (!initializing(s)) return s.error("parameter " + pr->name + " is fixed after initialization");
      if (!std::isfinite(value[i])) return s.fail("parameter " + pr->name + " is not finite");
      s.par[idx] = value[i];
      s.observed = s.acted = false;  // a provisional start (initial_observe) is made again
    }
    return fmi2OK;
  });
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  return guarded(c, "fmi2GetInteger", [&](Instance& s) {
    if (nvr && (!vr || !value)) return s.error("fmi2GetInteger: null arrays");
    for (size_t i = 0; i < nvr; ++i) {
      size_t idx = 0;
      if (!parameter(s, vr[i], true, &idx))
        return s.error("fmi2GetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
      value[i] = fmi2Integer(s.par[idx]);
    }
    return fmi2OK;
  });
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  return guarded(c, "fmi2SetInteger", [&](Instance& s) {
    if (nvr && (!vr || !value)) return s.error("fmi2SetInteger: null arrays");
    for (size_t i = 0; i < nvr; ++i) {
      size_t idx = 0;
      const auto* pr = parameter(s, vr[i], true, &idx);
      if (!pr) return s.error("fmi2SetInteger: no Integer variable has value reference " + std::to_string(vr[i]));
      if (!initializing(s)) return s.error("parameter " + pr->name + " is fixed after initialization");
      s.par[idx] = double(value[i]);
      s.observed = s.acted = false;
    }
    return fmi2OK;
  });
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2Boolean[]) {
  return guarded(c, "fmi2GetBoolean", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2GetBoolean (the FMU has no Boolean variables)") : fmi2OK;
  });
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2Boolean[]) {
  return guarded(c, "fmi2SetBoolean", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2SetBoolean (the FMU has no Boolean variables)") : fmi2OK;
  });
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2String[]) {
  return guarded(c, "fmi2GetString", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2GetString (the FMU has no String variables)") : fmi2OK;
  });
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2String[]) {
  return guarded(c, "fmi2SetString", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2SetString (the FMU has no String variables)") : fmi2OK;
  });
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state) {
  return guarded(c, "fmi2GetFMUstate", [&](Instance& s) {
    if (!state) return s.error("fmi2GetFMUstate: no state pointer");
    if (s.part) return unsupported(s, "fmi2GetFMUstate (a plant or leader FMU)");
    if (!s.eng) return s.error("fmi2GetFMUstate is available after fmi2ExitInitializationMode");
    if (s.mode == Mode::Failed) return s.error("the instance failed (" + s.failure + "); there is no state to save");
    SavedState* st = *state ? static_cast<SavedState*>(*state) : new SavedState();
    *st = s.save();
    *state = st;
    return fmi2OK;
  });
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
  return guarded(c, "fmi2SetFMUstate", [&](Instance& s) {
    if (s.part) return unsupported(s, "fmi2SetFMUstate (a plant or leader FMU)");
    if (!state) return s.error("fmi2SetFMUstate: no state");
    if (!s.eng && s.mode == Mode::Instantiated) s.mode = Mode::Initialization;
    return s.restore(*static_cast<SavedState*>(state));
  });
}

fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate* state) {
  try {
    if (state) {
      delete static_cast<SavedState*>(*state);
      *state = nullptr;
    }
    return fmi2OK;
  } catch (...) {
    return fmi2Error;
  }
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) {
  return guarded(c, "fmi2SerializedFMUstateSize", [&](Instance& s) {
    if (!state || !size) return s.error("fmi2SerializedFMUstateSize: null arguments");
    *size = serialize(*static_cast<SavedState*>(state)).size();
    return fmi2OK;
  });
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte buf[], size_t size) {
  return guarded(c, "fmi2SerializeFMUstate", [&](Instance& s) {
    if (!state || !buf) return s.error("fmi2SerializeFMUstate: null arguments");
    const auto bytes = serialize(*static_cast<SavedState*>(state));
    if (size < bytes.size())
      return s.error("fmi2SerializeFMUstate: the buffer holds " + std::to_string(size) + " bytes, the state needs " +
                     std::to_string(bytes.size()));
    std::memcpy(buf, bytes.data(), bytes.size());
    return fmi2OK;
  });
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size, fmi2FMUstate* state) {
  return guarded(c, "fmi2DeSerializeFMUstate", [&](Instance& s) {
    if (!state) return s.error("fmi2DeSerializeFMUstate: no state pointer");
    if (!buf) return s.error("fmi2DeSerializeFMUstate: no buffer");
    auto st = std::make_unique<SavedState>();
    const std::string why = deserialize(buf, size, *st);
    if (!why.empty()) return s.error(why);
    if (st->guid != s.exported.guid) return s.error("the serialized state belongs to another FMU (GUID " + st->guid + ")");
    delete static_cast<SavedState*>(*state);
    *state = st.release();
    return fmi2OK;
  });
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference[], size_t,
                                        const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]) {
  return guarded(c, "fmi2GetDirectionalDerivative",
                 [&](Instance& s) { return unsupported(s, "fmi2GetDirectionalDerivative"); });
}

// ---- co-simulation
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                       const fmi2Real[]) {
  return guarded(c, "fmi2SetRealInputDerivatives", [&](Instance& s) {
    return unsupported(s, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
  });
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                        fmi2Real[]) {
  return guarded(c, "fmi2GetRealOutputDerivatives", [&](Instance& s) {
    return unsupported(s, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
  });
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean) {
  return guarded(c, "fmi2DoStep",
                 [&](Instance& s) { return s.do_step(currentCommunicationPoint, communicationStepSize); });
}

fmi2Status fmi2CancelStep(fmi2Component c) {
  return guarded(c, "fmi2CancelStep", [&](Instance& s) { return unsupported(s, "fmi2CancelStep (doStep is synchronous)"); });
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind, fmi2Status*) {
  return guarded(c, "fmi2GetStatus", [&](Instance& s) { return unsupported(s, "fmi2GetStatus (doStep is synchronous)"); });
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real* value) {
  return guarded(c, "fmi2GetRealStatus", [&](Instance& s) {
    if (!value) return s.error("fmi2GetRealStatus: no value pointer");
    if (kind != fmi2LastSuccessfulTime) return unsupported(s, "fmi2GetRealStatus of this kind");
    *value = s.now();
    return fmi2OK;
  });
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind, fmi2Integer*) {
  return guarded(c, "fmi2GetIntegerStatus", [&](Instance& s) { return unsupported(s, "fmi2GetIntegerStatus"); });
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean* value) {
  return guarded(c, "fmi2GetBooleanStatus", [&](Instance& s) {
    if (!value) return s.error("fmi2GetBooleanStatus: no value pointer");
    if (kind != fmi2Terminated) return unsupported(s, "fmi2GetBooleanStatus of this kind");
    *value = fmi2False;
    return fmi2OK;
  });
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind, fmi2String*) {
  return guarded(c, "fmi2GetStringStatus", [&](Instance& s) { return unsupported(s, "fmi2GetStringStatus"); });
}

// ---- model exchange: not this FMU's interface, but every symbol is there
#define NOISESEL_ME_ONLY(call, what) \
  return guarded(c, call, [&](Instance& s) { return unsupported(s, "model exchange (" what ")"); })
fmi2Status fmi2EnterEventMode(fmi2Component c) { NOISESEL_ME_ONLY("fmi2EnterEventMode", "fmi2EnterEventMode"); }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo*) {
  NOISESEL_ME_ONLY("fmi2NewDiscreteStates", "fmi2NewDiscreteStates");
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
  NOISESEL_ME_ONLY("fmi2EnterContinuousTimeMode", "fmi2EnterContinuousTimeMode");
}
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean, fmi2Boolean*, fmi2Boolean*) {
  NOISESEL_ME_ONLY("fmi2CompletedIntegratorStep", "fmi2CompletedIntegratorStep");
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real) { NOISESEL_ME_ONLY("fmi2SetTime", "fmi2SetTime"); }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real[], size_t) {
  NOISESEL_ME_ONLY("fmi2SetContinuousStates", "fmi2SetContinuousStates");
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real[], size_t) {
  NOISESEL_ME_ONLY("fmi2GetDerivatives", "fmi2GetDerivatives");
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real[], size_t) {
  NOISESEL_ME_ONLY("fmi2GetEventIndicators", "fmi2GetEventIndicators");
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real[], size_t) {
  NOISESEL_ME_ONLY("fmi2GetContinuousStates", "fmi2GetContinuousStates");
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real[], size_t) {
  NOISESEL_ME_ONLY("fmi2GetNominalsOfContinuousStates", "fmi2GetNominalsOfContinuousStates");
}
#undef NOISESEL_ME_ONLY

}  // extern "C"
