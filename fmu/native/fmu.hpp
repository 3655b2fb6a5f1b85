// noisesel's native FMUs: FMI 2.0 and FMI 3.0 co-simulation over the compiled core.  One library serves
// three kinds of FMU, in either version; the resources folder says which (follower.txt, plant.txt or
// leader.txt), and an FMI 3 FMU's settings also list its arrays and dimensions.
//
// A follower instance is one follower's controller: its CD-UKF, its inverse-Wishart noise estimators,
// its neighbour selection and its NTSM law, exactly as the core runs them in a simulation (an Engine
// with one local agent in a network of n_net).  This library adds no numerics: it maps FMI calls onto
// the engine's steps, with the timing of the pythonfmu slave (fmu/noisesel_follower.py, docs/fmu.md):
//
//   set y[*]                  -> message.* and estimate.* reflect the update with y_k (observe)
//   set leader.*, neighbor*.* -> tau[*] and neighbor*.selection[*] reflect the law at t_k (act)
//   fmi2DoStep(t_k, h)        -> commits the point: the filter is at t_k+1 with tau_k held
//
// Exported without feedthrough (io.feedthrough 0, for a generic master: noisesel export-ssp), the
// outputs are only those the last fmi2DoStep computed.  A plant instance integrates one robot's
// forward dynamics and measures it; a leader instance plays the leader's reference.
//
// The resources folder holds what noisesel export-fmu / export-ssp wrote (noisesel/fmu/native.py,
// noisesel/fmu/ssp.py):
//   engine.txt    the core's EngineConfig in its text form, read by the core's own reader
//                 (noisesel/native/config.hpp): the follower's and the plant's settings
//   model.txt     Pinocchio's text serialization of the reduced robot model (not for the leader)
//   follower.txt, plant.txt, leader.txt: what only the FMU knows: its identity, its variables and
//                 tunable parameters, the agent and its neighbours (a plant's and the leader's
//                 time-driven inputs are engine.txt's inputs section)
//
// Files:  fmi2.cpp and fmi3.cpp (the two versions' entry points, nothing else), values.cpp (what both
// share: instantiation, values by scalar value reference, states, the guard), instance.cpp (modes,
// variables, parameters), follower.cpp, parts.cpp (plant, leader), state.cpp (saved and serialized
// states), resources.cpp (reading them).
//
// There is no global mutable state: every instance owns its engine, so instances of one FMU, or of
// FMUs of different robots, may live in one process and be stepped from different threads.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "engine.hpp"

namespace nsfmu {

using noisesel::Engine;

// The status of a call, with the values of fmi2Status and fmi3Status alike (the front ends cast it).
enum Status : int { kOK = 0, kWarning = 1, kDiscard = 2, kError = 3, kFatal = 4 };

constexpr int kSettingsFormat = 2;       // the "format" line of follower.txt, plant.txt and leader.txt
constexpr long kMaxStepsPerCall = 100000;  // sensor periods one fmi2DoStep may take (docs/fmu.md)
constexpr size_t kMaxResourceBytes = size_t(64) << 20;

// ------------------------------------------------------------------ resources (resources.cpp)
// A regular file of at most max_bytes, whole; throws with the path and the reason otherwise.
std::string read_file(const std::string& path, size_t max_bytes = kMaxResourceBytes);
// little-endian float64, exactly count of them
std::vector<double> read_table(const std::string& path, size_t count);
std::string path_from_uri(const char* uri);
bool is_file(const std::string& path);
std::string precise(double x);  // every digit a double needs

// One of follower.txt, plant.txt, leader.txt.  One entry per line: a key and its numbers
// ("key v1 v2 ..."), or
//   var <vr> <group> <offset> <name>              an input or output
//   param <vr> <integer> <start> <name> <key>     a tunable parameter: it sets engine.txt's key
//                                                 (its [j]-th entry for a per-joint name, else the first)
// '#' starts a comment line.
struct PartSettings {
  std::string file;
  std::map<std::string, std::vector<double>> values;
  std::string guid;
  struct Var { unsigned vr; std::string group; int offset; std::string name; };
  struct Param { unsigned vr; bool integer; double start; std::string name; std::string key; int index; };
  // FMI 3: an array variable, value reference vr, made of the scalars first .. first + count - 1 above;
  // a structural parameter (a dimension), which takes only its value
  struct Array { unsigned vr; unsigned first; int count; std::string name; };
  struct Structural { unsigned vr; std::string name; double value; };
  std::vector<Var> vars;
  std::vector<Param> params;
  std::vector<Array> arrays;
  std::vector<Structural> structurals;
  long long time_vr = -1;  // FMI 3: the independent variable's value reference, or -1

  const std::vector<double>& at(const std::string& key) const;
  bool has(const std::string& key) const { return values.count(key) > 0; }
  double num(const std::string& key) const;
  long whole(const std::string& key, long lo, long hi) const;  // an integer in [lo, hi], or throws
};
PartSettings read_settings(const std::string& path);
// engine.txt through the core's reader; throws with every problem
noisesel::EngineConfig read_engine_config(const std::string& path);

// ------------------------------------------------------------------ the plant and leader (parts.cpp)
// A part keeps its variables in named arrays (the `group` of its var lines).  Its outputs at t_k are
// the values at t_k; no output depends on an input at the same point, so a generic master's one-step
// exchange is exact.
struct Part {
  std::map<std::string, std::vector<double>> arrays;  // by group: inputs and outputs
  std::vector<std::string> inputs;                    // the groups that are inputs
  long origin = 0;                                    // the step of the start time (t0 = origin h)
  virtual ~Part() = default;
  virtual void restart() = 0;                      // the state at t0 (instantiate, reset)
  virtual std::string step(long k, double t) = 0;  // from point k to k + 1: "" or why not
  bool is_input(const std::vector<double>* a) const;
};
std::unique_ptr<Part> make_plant(std::shared_ptr<const noisesel::dyn::Model> model, const PartSettings& s,
                                 const noisesel::EngineConfig& cfg);
std::unique_ptr<Part> make_leader(const PartSettings& s, const noisesel::EngineConfig& cfg);

// ------------------------------------------------------------------ saved states (state.cpp)
// A saved state: the instance's fields, by name, as doubles (integers are exact up to 2^53).
struct SavedState {
  std::string guid;
  std::vector<std::pair<std::string, std::vector<double>>> fields;
};
std::vector<char> serialize(const SavedState& st);
// "" and the state, or why the buffer is not a state of this format
std::string deserialize(const char* buf, size_t size, SavedState& st);

// The engine's evolving state, copied out and back (a point's "before" snapshot).
struct Snapshot {
  std::vector<std::vector<double>> parts;
  void take(Engine& e);
  void give(Engine& e) const;  // sizes as saved: check Engine::invariant_problem after
};

enum class Mode { Instantiated, Initialization, Stepping, Terminated, Failed };

// ------------------------------------------------------------------ one instance
struct Instance {
  std::string name;
  std::string api = "fmi2";         // the front end's prefix, in messages ("fmi2", "fmi3")
  std::function<void(Status, const char* category, const std::string& message)> logger;  // the importer's
  bool logging = false;
  std::string resources;
  std::shared_ptr<const noisesel::dyn::Model> model;
  PartSettings exported;            // as exported (reset returns here)
  noisesel::EngineConfig engine_cfg;  // as exported; the parameters are applied to a copy
  std::unique_ptr<Engine> eng;
  std::unique_ptr<Part> part;       // a plant or leader FMU (then the follower's members are unused)
  bool feedthrough = true;          // the follower's outputs follow its inputs at the current point
  Mode mode = Mode::Instantiated;
  std::string failure;              // why the instance refuses to step (Mode::Failed)

  int m = 0, p = 0, n_net = 0, agent = 0;  // agent is 1-based
  double h = 0.0, t0 = 0.0;
  long k = 0;                               // communication points committed since the start
  std::vector<int> neighbors;               // 1-based
  // variables: inputs, outputs, parameters
  std::vector<double> y, lead, nbr, tau, msg, est, sel, par;
  std::map<unsigned, std::pair<std::vector<double>*, int>> reals;  // vr -> (array, offset)
  std::map<unsigned, int> param_of;                                 // vr -> parameter index
  // the current point: what is computed, and the engine before it
  bool observed = false, acted = false;       // outputs valid for the current inputs
  bool obs_taken = false, act_taken = false;  // the snapshots below are of this point
  Snapshot before_observe, before_act;
  std::vector<double> ib_q, ib_qd, ib_qdd, ib_nl;  // the inbox (n_net, m) of act

  // instance.cpp
  void log(Status st, const std::string& msg_) const;
  Status fail(const std::string& why);   // refuse to step until reset
  Status error(const std::string& why);  // an error that leaves the instance as it was
  void load(const std::string& resources_);
  bool is_input(const std::vector<double>* arr) const;
  std::string vr_name(unsigned vr) const;
  std::string input_name(const std::vector<double>* arr, int offset, unsigned vr) const;
  Status configure();                    // exitInitializationMode: the parameters, then the engine
  Status do_step(double t, double dt);
  Status reset();

  // values.cpp: what both front ends' entry points do, by scalar value reference (FMI 2's; an FMI 3
  // front end expands its arrays with expand first)
  Status setup(double start_time);                                  // the experiment's start
  Status get_reals(const unsigned* vr, size_t nvr, double* value);
  Status set_reals(const unsigned* vr, size_t nvr, const double* value);
  Status get_integers(const unsigned* vr, size_t nvr, long long* value);
  Status set_integers(const unsigned* vr, size_t nvr, const long long* value);
  Status save_state(SavedState** state);                            // a new or reused saved state
  Status restore_state(const SavedState* state);
  Status deserialize_state(const char* buf, size_t size, SavedState** state);
  Status serialized_size(const SavedState* state, size_t* size);
  Status serialize_state(const SavedState* state, char* buf, size_t size);
  // FMI 3: the scalars of array variables vr[0 .. nvr); "" or why not (no such variable, a wrong count)
  std::string expand(const unsigned* vr, size_t nvr, size_t nvalues, std::vector<unsigned>& scalars) const;
  std::map<unsigned, std::pair<unsigned, int>> array_of;            // FMI 3 vr -> (first scalar, count)
  double now() const { return t0 + double(k) * h; }

  // follower.cpp
  void load_follower();
  bool initial_observe();
  bool observe();
  bool act();
  void report_events();
  std::string lead_name(int i) const;
  std::string nbr_name(int i) const;

  // state.cpp
  template <class F>
  void state_fields(F&& f);
  SavedState save();
  Status restore(const SavedState& st);
  std::string invariant_problem();
};

// No C++ exception crosses the C API: whatever escapes an entry point fails the instance with a
// log line and an error status (values.cpp).
Status guard_failure(void* c, const char* where);
inline Instance* as_instance(void* c) { return static_cast<Instance*>(c); }

// body() with every exception turned into a failed instance and an error (no C++ exception crosses
// the C API); a null instance is an error too
template <class F>
Status guarded(void* c, const char* where, F&& body) {
  try {
    if (!c) return kError;
    return body(*as_instance(c));
  } catch (...) {
    return guard_failure(c, where);
  }
}

Status free_state(SavedState** state);
// a call this FMU does not support: logged, an error
Status unsupported(Instance& s, const std::string& what);

// One new instance from the FMU's resources folder (a file: URI for FMI 2, a path for FMI 3), or null
// with the reason logged: the front ends' instantiate, with their logger and prefix.
Instance* instantiate(const char* instance_name, const char* token, const char* resources, bool uri,
                      const std::string& api, std::function<void(Status, const char*, const std::string&)> logger,
                      bool logging);

}  // namespace nsfmu
