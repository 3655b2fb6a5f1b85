// The FMI 3.0 co-simulation entry points of the native FMUs (fmu.hpp), the twin of fmi2.cpp over the
// same instance code (values.cpp, instance.cpp).  Only what FMI 3 adds is here: array variables (each
// value reference expanded into the scalars that the FMI 2 front end sets one by one), the dimensions as
// structural parameters (m and p, which take only their exported values), and the new calls' shapes.
// No event mode, no intermediate update, no clocks: the step is a synchronous doStep.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "fmi3Functions.h"
#include "fmu.hpp"

namespace nsfmu {
namespace {

fmi3Status st3(Status s) { return static_cast<fmi3Status>(s); }

template <class F>
fmi3Status guard3(fmi3Instance c, const char* where, F&& body) {
  return st3(guarded(c, where, std::forward<F>(body)));
}

const PartSettings::Structural* structural(const Instance& s, fmi3ValueReference vr) {
  for (const auto& d : s.exported.structurals)
    if (d.vr == vr) return &d;
  return nullptr;
}

// values of array variables: expand, then the shared scalar call
template <class F>
Status with_scalars(Instance& s, const char* fn, const fmi3ValueReference vr[], size_t nvr, size_t nvalues, F&& call) {
  std::vector<unsigned> scalars;
  const std::string why = s.expand(vr, nvr, nvalues, scalars);
  if (!why.empty()) return s.error(std::string(fn) + ": " + why);
  return call(scalars);
}

Status get_float64(Instance& s, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[], size_t nv) {
  if (nv && !values) return s.error("fmi3GetFloat64: null arrays");
  if (nvr && !vr) return s.error("fmi3GetFloat64: null value references");
  const long long tvr = s.exported.time_vr;
  if (tvr < 0 || std::find(vr, vr + nvr, fmi3ValueReference(tvr)) == vr + nvr)
    return with_scalars(s, "fmi3GetFloat64", vr, nvr, nv, [&](const std::vector<unsigned>& sc) {
      return s.get_reals(sc.data(), sc.size(), values);
    });
  size_t at = 0;  // the time among the arrays: one reference at a time
  for (size_t i = 0; i < nvr; ++i) {
    if (vr[i] == fmi3ValueReference(tvr)) {
      if (at >= nv) return s.error("fmi3GetFloat64: the variables hold more than nValues values");
      values[at++] = s.now();
      continue;
    }
    auto it = s.array_of.find(vr[i]);
    const size_t count = it == s.array_of.end() ? 0 : size_t(it->second.second);
    if (at + count > nv) return s.error("fmi3GetFloat64: the variables hold more than nValues values");
    const Status st = with_scalars(s, "fmi3GetFloat64", &vr[i], 1, count, [&](const std::vector<unsigned>& sc) {
      return s.get_reals(sc.data(), sc.size(), values + at);
    });
    if (st != kOK) return st;
    at += count;
  }
  return at == nv ? kOK : s.error("fmi3GetFloat64: the variables hold " + std::to_string(at) + " values, nValues is " +
                                  std::to_string(nv));
}

Status set_float64(Instance& s, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 values[], size_t nv) {
  if (nv && !values) return s.error("fmi3SetFloat64: null arrays");
  return with_scalars(s, "fmi3SetFloat64", vr, nvr, nv,
                              [&](const std::vector<unsigned>& sc) { return s.set_reals(sc.data(), sc.size(), values); });
}

Status get_int32(Instance& s, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[], size_t nv) {
  if (nv && !values) return s.error("fmi3GetInt32: null arrays");
  return with_scalars(s, "fmi3GetInt32", vr, nvr, nv, [&](const std::vector<unsigned>& sc) {
    std::vector<long long> v(sc.size());
    const Status st = s.get_integers(sc.data(), sc.size(), v.data());
    for (size_t i = 0; st == kOK && i < v.size(); ++i) values[i] = fmi3Int32(v[i]);
    return st;
  });
}

Status set_int32(Instance& s, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[], size_t nv) {
  if (nv && !values) return s.error("fmi3SetInt32: null arrays");
  return with_scalars(s, "fmi3SetInt32", vr, nvr, nv, [&](const std::vector<unsigned>& sc) {
    std::vector<long long> v(values, values + sc.size());
    return s.set_integers(sc.data(), sc.size(), v.data());
  });
}

Status get_uint64(Instance& s, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 values[], size_t nv) {
  if ((nvr && !vr) || (nv && !values)) return s.error("fmi3GetUInt64: null arrays");
  if (nv != nvr) return s.error("fmi3GetUInt64: the structural parameters hold one value each");
  for (size_t i = 0; i < nvr; ++i) {
    const auto* d = structural(s, vr[i]);
    if (!d) return s.error("fmi3GetUInt64: no UInt64 variable has value reference " + std::to_string(vr[i]));
    values[i] = fmi3UInt64(d->value);
  }
  return kOK;
}

Status set_uint64(Instance& s, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 values[], size_t nv) {
  if ((nvr && !vr) || (nv && !values)) return s.error("fmi3SetUInt64: null arrays");
  if (nv != nvr) return s.error("fmi3SetUInt64: the structural parameters hold one value each");
  for (size_t i = 0; i < nvr; ++i) {
    const auto* d = structural(s, vr[i]);
    if (!d) return s.error("fmi3SetUInt64: no UInt64 variable has value reference " + std::to_string(vr[i]));
    if (double(values[i]) != d->value)
      return s.error("structural parameter " + d->name + " is " + precise(d->value) + ", fixed by the exported "
                     "robot and graph (re-export the FMU for another value), not " + std::to_string(values[i]));
  }
  return kOK;
}

// a type this FMU declares no variable of: an error unless nothing is asked
Status none_of(Instance& s, const char* fn, size_t nvr) {
  return nvr ? unsupported(s, std::string(fn) + " (the FMU has no variable of this type)") : kOK;
}

}  // namespace
}  // namespace nsfmu

using namespace nsfmu;

extern "C" {

const char* fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t, const fmi3String[]) {
  return guard3(c, "fmi3SetDebugLogging", [&](Instance& s) {
    s.logging = on;
    return kOK;
  });
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
  if (log) log(env, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
  return nullptr;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean, const fmi3ValueReference[],
                                         size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback) {
  try {
    auto logger = [env, logMessage](Status st, const char* category, const std::string& message) {
      if (logMessage) logMessage(env, st3(st), category, message.c_str());
    };
    if (eventModeUsed) {
      logger(kError, "logStatusError", "this FMU has no event mode (hasEventMode is false)");
      return nullptr;
    }
    if (nRequiredIntermediateVariables) {
      logger(kError, "logStatusError", "this FMU provides no intermediate update");
      return nullptr;
    }
    return instantiate(instanceName, instantiationToken, resourcePath, false, "fmi3", logger, loggingOn);
  } catch (...) {
    return nullptr;
  }
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                               fmi3ClockUpdateCallback, fmi3LockPreemptionCallback,
                                               fmi3UnlockPreemptionCallback) {
  if (log) log(env, fmi3Error, "logStatusError", "this FMU supports co-simulation only");
  return nullptr;
}

void fmi3FreeInstance(fmi3Instance c) {
  try {
    delete as_instance(c);
  } catch (...) {
  }
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean, fmi3Float64, fmi3Float64 startTime, fmi3Boolean,
                                       fmi3Float64) {
  return guard3(c, "fmi3EnterInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Instantiated)
      return s.error("fmi3EnterInitializationMode is allowed only once, after fmi3Instantiate or fmi3Reset");
    const Status st = s.setup(startTime);
    if (st != kOK) return st;
    s.mode = Mode::Initialization;
    return kOK;
  });
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
  return guard3(c, "fmi3ExitInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Initialization) return s.error("fmi3ExitInitializationMode outside initialization mode");
    return s.configure();
  });
}

fmi3Status fmi3EnterEventMode(fmi3Instance c) {
  return guard3(c, "fmi3EnterEventMode", [&](Instance& s) { return unsupported(s, "fmi3EnterEventMode"); });
}

fmi3Status fmi3Terminate(fmi3Instance c) {
  return guard3(c, "fmi3Terminate", [&](Instance& s) {
    s.mode = Mode::Terminated;
    return kOK;
  });
}

fmi3Status fmi3Reset(fmi3Instance c) {
  return guard3(c, "fmi3Reset", [&](Instance& s) { return s.reset(); });
}

// ---- values
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
  return guard3(c, "fmi3GetFloat64", [&](Instance& s) { return get_float64(s, vr, nvr, v, nv); });
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[],
                          size_t nv) {
  return guard3(c, "fmi3SetFloat64", [&](Instance& s) { return set_float64(s, vr, nvr, v, nv); });
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
  return guard3(c, "fmi3GetInt32", [&](Instance& s) { return get_int32(s, vr, nvr, v, nv); });
}
fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 v[], size_t nv) {
  return guard3(c, "fmi3SetInt32", [&](Instance& s) { return set_int32(s, vr, nvr, v, nv); });
}
fmi3Status fmi3GetUInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 v[], size_t nv) {
  return guard3(c, "fmi3GetUInt64", [&](Instance& s) { return get_uint64(s, vr, nvr, v, nv); });
}
fmi3Status fmi3SetUInt64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 v[],
                         size_t nv) {
  return guard3(c, "fmi3SetUInt64", [&](Instance& s) { return set_uint64(s, vr, nvr, v, nv); });
}

#define NOISESEL_NONE(Name, T)                                                                            \
  fmi3Status fmi3Get##Name(fmi3Instance c, const fmi3ValueReference[], size_t nvr, T[], size_t) {         \
    return guard3(c, "fmi3Get" #Name, [&](Instance& s) { return none_of(s, "fmi3Get" #Name, nvr); });     \
  }                                                                                                       \
  fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference[], size_t nvr, const T[], size_t) {   \
    return guard3(c, "fmi3Set" #Name, [&](Instance& s) { return none_of(s, "fmi3Set" #Name, nvr); });     \
  }
NOISESEL_NONE(Float32, fmi3Float32)
NOISESEL_NONE(Int8, fmi3Int8)
NOISESEL_NONE(UInt8, fmi3UInt8)
NOISESEL_NONE(Int16, fmi3Int16)
NOISESEL_NONE(UInt16, fmi3UInt16)
NOISESEL_NONE(UInt32, fmi3UInt32)
NOISESEL_NONE(Int64, fmi3Int64)
NOISESEL_NONE(Boolean, fmi3Boolean)
NOISESEL_NONE(String, fmi3String)
#undef NOISESEL_NONE

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference[], size_t nvr, size_t[], fmi3Binary[], size_t) {
  return guard3(c, "fmi3GetBinary", [&](Instance& s) { return none_of(s, "fmi3GetBinary", nvr); });
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference[], size_t nvr, const size_t[], const fmi3Binary[],
                         size_t) {
  return guard3(c, "fmi3SetBinary", [&](Instance& s) { return none_of(s, "fmi3SetBinary", nvr); });
}
fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference[], size_t nvr, fmi3Clock[]) {
  return guard3(c, "fmi3GetClock", [&](Instance& s) { return none_of(s, "fmi3GetClock", nvr); });
}
fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference[], size_t nvr, const fmi3Clock[]) {
  return guard3(c, "fmi3SetClock", [&](Instance& s) { return none_of(s, "fmi3SetClock", nvr); });
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference, size_t*) {
  return guard3(c, "fmi3GetNumberOfVariableDependencies", [&](Instance& s) {
    return unsupported(s, "fmi3GetNumberOfVariableDependencies (the model description lists them)");
  });
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference, size_t[], fmi3ValueReference[], size_t[],
                                       fmi3DependencyKind[], size_t) {
  return guard3(c, "fmi3GetVariableDependencies", [&](Instance& s) {
    return unsupported(s, "fmi3GetVariableDependencies (the model description lists them)");
  });
}

// ---- saved states: the FMI 2 front end's format, versioned and checksummed (state.cpp)
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState* state) {
  return guard3(c, "fmi3GetFMUState", [&](Instance& s) { return s.save_state(reinterpret_cast<SavedState**>(state)); });
}
fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
  return guard3(c, "fmi3SetFMUState", [&](Instance& s) { return s.restore_state(static_cast<SavedState*>(state)); });
}
fmi3Status fmi3FreeFMUState(fmi3Instance, fmi3FMUState* state) {
  return st3(free_state(reinterpret_cast<SavedState**>(state)));
}
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t* size) {
  return guard3(c, "fmi3SerializedFMUStateSize",
                [&](Instance& s) { return s.serialized_size(static_cast<SavedState*>(state), size); });
}
fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte buf[], size_t size) {
  return guard3(c, "fmi3SerializeFMUState", [&](Instance& s) {
    return s.serialize_state(static_cast<SavedState*>(state), reinterpret_cast<char*>(buf), size);
  });
}
fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte buf[], size_t size, fmi3FMUState* state) {
  return guard3(c, "fmi3DeserializeFMUState", [&](Instance& s) {
    return s.deserialize_state(reinterpret_cast<const char*>(buf), size, reinterpret_cast<SavedState**>(state));
  });
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference[], size_t, const fmi3ValueReference[],
                                        size_t, const fmi3Float64[], size_t, fmi3Float64[], size_t) {
  return guard3(c, "fmi3GetDirectionalDerivative",
                [&](Instance& s) { return unsupported(s, "fmi3GetDirectionalDerivative"); });
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference[], size_t, const fmi3ValueReference[],
                                    size_t, const fmi3Float64[], size_t, fmi3Float64[], size_t) {
  return guard3(c, "fmi3GetAdjointDerivative", [&](Instance& s) { return unsupported(s, "fmi3GetAdjointDerivative"); });
}

// ---- configuration mode: the structural parameters, which keep their values (fmi3SetUInt64)
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
  return guard3(c, "fmi3EnterConfigurationMode", [&](Instance& s) {
    return s.mode == Mode::Instantiated ? kOK : s.error("fmi3EnterConfigurationMode is allowed only after "
                                                        "fmi3Instantiate or fmi3Reset (no reconfiguration)");
  });
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
  return guard3(c, "fmi3ExitConfigurationMode", [&](Instance& s) {
    return s.mode == Mode::Instantiated ? kOK : s.error("fmi3ExitConfigurationMode outside configuration mode");
  });
}

#define NOISESEL_NO_CLOCKS(call, ...)                                                     \
  fmi3Status call(fmi3Instance c, __VA_ARGS__) {                                          \
    return guard3(c, #call, [&](Instance& s) { return unsupported(s, #call " (no clocks)"); }); \
  }
NOISESEL_NO_CLOCKS(fmi3GetIntervalDecimal, const fmi3ValueReference[], size_t, fmi3Float64[], fmi3IntervalQualifier[])
NOISESEL_NO_CLOCKS(fmi3GetIntervalFraction, const fmi3ValueReference[], size_t, fmi3UInt64[], fmi3UInt64[],
                   fmi3IntervalQualifier[])
NOISESEL_NO_CLOCKS(fmi3GetShiftDecimal, const fmi3ValueReference[], size_t, fmi3Float64[])
NOISESEL_NO_CLOCKS(fmi3GetShiftFraction, const fmi3ValueReference[], size_t, fmi3UInt64[], fmi3UInt64[])
NOISESEL_NO_CLOCKS(fmi3SetIntervalDecimal, const fmi3ValueReference[], size_t, const fmi3Float64[])
NOISESEL_NO_CLOCKS(fmi3SetIntervalFraction, const fmi3ValueReference[], size_t, const fmi3UInt64[], const fmi3UInt64[])
NOISESEL_NO_CLOCKS(fmi3SetShiftDecimal, const fmi3ValueReference[], size_t, const fmi3Float64[])
NOISESEL_NO_CLOCKS(fmi3SetShiftFraction, const fmi3ValueReference[], size_t, const fmi3UInt64[], const fmi3UInt64[])
NOISESEL_NO_CLOCKS(fmi3ActivateModelPartition, fmi3ValueReference, fmi3Float64)
#undef NOISESEL_NO_CLOCKS

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
  return guard3(c, "fmi3EvaluateDiscreteStates", [&](Instance& s) { return unsupported(s, "event mode"); });
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean*, fmi3Boolean*, fmi3Boolean*, fmi3Boolean*,
                                    fmi3Boolean*, fmi3Float64*) {
  return guard3(c, "fmi3UpdateDiscreteStates", [&](Instance& s) { return unsupported(s, "event mode"); });
}

// ---- model exchange: not this FMU's interface, but every symbol is there
#define NOISESEL_ME_ONLY(call, ...)                                                              \
  fmi3Status call(fmi3Instance c, __VA_ARGS__) {                                                 \
    return guard3(c, #call, [&](Instance& s) { return unsupported(s, "model exchange (" #call ")"); }); \
  }
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
  return guard3(c, "fmi3EnterContinuousTimeMode", [&](Instance& s) { return unsupported(s, "model exchange"); });
}
NOISESEL_ME_ONLY(fmi3CompletedIntegratorStep, fmi3Boolean, fmi3Boolean*, fmi3Boolean*)
NOISESEL_ME_ONLY(fmi3SetTime, fmi3Float64)
NOISESEL_ME_ONLY(fmi3SetContinuousStates, const fmi3Float64[], size_t)
NOISESEL_ME_ONLY(fmi3GetContinuousStateDerivatives, fmi3Float64[], size_t)
NOISESEL_ME_ONLY(fmi3GetEventIndicators, fmi3Float64[], size_t)
NOISESEL_ME_ONLY(fmi3GetContinuousStates, fmi3Float64[], size_t)
NOISESEL_ME_ONLY(fmi3GetNominalsOfContinuousStates, fmi3Float64[], size_t)
NOISESEL_ME_ONLY(fmi3GetNumberOfEventIndicators, size_t*)
NOISESEL_ME_ONLY(fmi3GetNumberOfContinuousStates, size_t*)
#undef NOISESEL_ME_ONLY

// ---- co-simulation
fmi3Status fmi3EnterStepMode(fmi3Instance c) {
  return guard3(c, "fmi3EnterStepMode", [&](Instance& s) { return unsupported(s, "fmi3EnterStepMode (no event mode)"); });
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference[], size_t, const fmi3Int32[],
                                    fmi3Float64[], size_t) {
  return guard3(c, "fmi3GetOutputDerivatives", [&](Instance& s) {
    return unsupported(s, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder is 0)");
  });
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean, fmi3Boolean* eventHandlingNeeded, fmi3Boolean* terminateSimulation,
                      fmi3Boolean* earlyReturn, fmi3Float64* lastSuccessfulTime) {
  return guard3(c, "fmi3DoStep", [&](Instance& s) {
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    const Status st = s.do_step(currentCommunicationPoint, communicationStepSize);
    if (lastSuccessfulTime) *lastSuccessfulTime = s.now();
    return st;
  });
}

}  // extern "C"
