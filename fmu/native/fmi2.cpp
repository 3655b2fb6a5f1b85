// The FMI 2.0 entry points of the native FMUs (fmu.hpp): each maps its call onto the shared instance code
// (values.cpp, instance.cpp); fmi3.cpp is the FMI 3.0 twin.
#include <cmath>
#include <cstring>

#include "fmi2Functions.h"
#include "fmu.hpp"

namespace nsfmu {
namespace {

fmi2Status st2(Status s) { return static_cast<fmi2Status>(s); }

template <class F>
fmi2Status guard2(fmi2Component c, const char* where, F&& body) {
  return st2(guarded(c, where, std::forward<F>(body)));
}

}  // namespace
}  // namespace nsfmu

using namespace nsfmu;

extern "C" {

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t, const fmi2String[]) {
  return guard2(c, "fmi2SetDebugLogging", [&](Instance& s) {
    s.logging = on != fmi2False;
    return kOK;
  });
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions, fmi2Boolean,
                              fmi2Boolean loggingOn) {
  try {
    fmi2CallbackFunctions cb{};
    if (functions) cb = *functions;
    const std::string who = instanceName ? instanceName : "";
    // The message is passed as the format itself, with every '%' doubled and no variadic arguments:
    // correct for loggers that format (as the standard says) and for those that do not.
    auto logger = [cb, who](Status st, const char* category, const std::string& message) {
      if (!cb.logger) return;
      std::string fmt;
      fmt.reserve(message.size());
      for (char ch : message) {
        fmt += ch;
        if (ch == '%') fmt += '%';
      }
      cb.logger(cb.componentEnvironment, who.c_str(), st2(st), category, fmt.c_str());
    };
    if (fmuType != fmi2CoSimulation) {
      logger(kError, "logStatusError", "this FMU supports co-simulation only");
      return nullptr;
    }
    return instantiate(instanceName, fmuGUID, fmuResourceLocation, true, "fmi2", logger, loggingOn != fmi2False);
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
  return guard2(c, "fmi2SetupExperiment", [&](Instance& s) { return s.setup(startTime); });
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
  return guard2(c, "fmi2EnterInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Instantiated)
      return s.error("fmi2EnterInitializationMode is allowed only once, after fmi2Instantiate or fmi2Reset");
    s.mode = Mode::Initialization;
    return kOK;
  });
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
  return guard2(c, "fmi2ExitInitializationMode", [&](Instance& s) {
    if (s.mode != Mode::Initialization) return s.error("fmi2ExitInitializationMode outside initialization mode");
    return s.configure();
  });
}

fmi2Status fmi2Terminate(fmi2Component c) {
  return guard2(c, "fmi2Terminate", [&](Instance& s) {
    s.mode = Mode::Terminated;
    return kOK;
  });
}

fmi2Status fmi2Reset(fmi2Component c) {
  return guard2(c, "fmi2Reset", [&](Instance& s) { return s.reset(); });
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  return guard2(c, "fmi2GetReal", [&](Instance& s) { return s.get_reals(vr, nvr, value); });
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  return guard2(c, "fmi2SetReal", [&](Instance& s) { return s.set_reals(vr, nvr, value); });
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
  return guard2(c, "fmi2GetInteger", [&](Instance& s) {
    std::vector<long long> v(nvr);
    const Status st = s.get_integers(vr, nvr, v.data());
    if (st == kOK && value)
      for (size_t i = 0; i < nvr; ++i) value[i] = fmi2Integer(v[i]);
    return nvr && !value ? s.error("fmi2GetInteger: null arrays") : st;
  });
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
  return guard2(c, "fmi2SetInteger", [&](Instance& s) {
    if (nvr && !value) return s.error("fmi2SetInteger: null arrays");
    std::vector<long long> v(value, value + nvr);
    return s.set_integers(vr, nvr, v.data());
  });
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2Boolean[]) {
  return guard2(c, "fmi2GetBoolean", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2GetBoolean (the FMU has no Boolean variables)") : kOK;
  });
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2Boolean[]) {
  return guard2(c, "fmi2SetBoolean", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2SetBoolean (the FMU has no Boolean variables)") : kOK;
  });
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, fmi2String[]) {
  return guard2(c, "fmi2GetString", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2GetString (the FMU has no String variables)") : kOK;
  });
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference[], size_t nvr, const fmi2String[]) {
  return guard2(c, "fmi2SetString", [&](Instance& s) {
    return nvr ? unsupported(s, "fmi2SetString (the FMU has no String variables)") : kOK;
  });
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* state) {
  return guard2(c, "fmi2GetFMUstate", [&](Instance& s) { return s.save_state(reinterpret_cast<SavedState**>(state)); });
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
  return guard2(c, "fmi2SetFMUstate", [&](Instance& s) { return s.restore_state(static_cast<SavedState*>(state)); });
}

fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate* state) {
  return st2(free_state(reinterpret_cast<SavedState**>(state)));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t* size) {
  return guard2(c, "fmi2SerializedFMUstateSize",
                [&](Instance& s) { return s.serialized_size(static_cast<SavedState*>(state), size); });
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte buf[], size_t size) {
  return guard2(c, "fmi2SerializeFMUstate",
                [&](Instance& s) { return s.serialize_state(static_cast<SavedState*>(state), buf, size); });
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size, fmi2FMUstate* state) {
  return guard2(c, "fmi2DeSerializeFMUstate", [&](Instance& s) {
    return s.deserialize_state(buf, size, reinterpret_cast<SavedState**>(state));
  });
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference[], size_t,
                                        const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]) {
  return guard2(c, "fmi2GetDirectionalDerivative",
                 [&](Instance& s) { return unsupported(s, "fmi2GetDirectionalDerivative"); });
}

// ---- co-simulation
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                       const fmi2Real[]) {
  return guard2(c, "fmi2SetRealInputDerivatives", [&](Instance& s) {
    return unsupported(s, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
  });
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference[], size_t, const fmi2Integer[],
                                        fmi2Real[]) {
  return guard2(c, "fmi2GetRealOutputDerivatives", [&](Instance& s) {
    return unsupported(s, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
  });
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean) {
  return guard2(c, "fmi2DoStep",
                 [&](Instance& s) { return s.do_step(currentCommunicationPoint, communicationStepSize); });
}

fmi2Status fmi2CancelStep(fmi2Component c) {
  return guard2(c, "fmi2CancelStep", [&](Instance& s) { return unsupported(s, "fmi2CancelStep (doStep is synchronous)"); });
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind, fmi2Status*) {
  return guard2(c, "fmi2GetStatus", [&](Instance& s) { return unsupported(s, "fmi2GetStatus (doStep is synchronous)"); });
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real* value) {
  return guard2(c, "fmi2GetRealStatus", [&](Instance& s) {
    if (!value) return s.error("fmi2GetRealStatus: no value pointer");
    if (kind != fmi2LastSuccessfulTime) return unsupported(s, "fmi2GetRealStatus of this kind");
    *value = s.now();
    return kOK;
  });
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind, fmi2Integer*) {
  return guard2(c, "fmi2GetIntegerStatus", [&](Instance& s) { return unsupported(s, "fmi2GetIntegerStatus"); });
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean* value) {
  return guard2(c, "fmi2GetBooleanStatus", [&](Instance& s) {
    if (!value) return s.error("fmi2GetBooleanStatus: no value pointer");
    if (kind != fmi2Terminated) return unsupported(s, "fmi2GetBooleanStatus of this kind");
    *value = fmi2False;
    return kOK;
  });
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind, fmi2String*) {
  return guard2(c, "fmi2GetStringStatus", [&](Instance& s) { return unsupported(s, "fmi2GetStringStatus"); });
}

// ---- model exchange: not this FMU's interface, but every symbol is there
#define NOISESEL_ME_ONLY(call, what) \
  return guard2(c, call, [&](Instance& s) { return unsupported(s, "model exchange (" what ")"); })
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
