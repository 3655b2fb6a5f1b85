// noisesel's compiled core as a Python extension module (nanobind): the bindings only.
//
// The numerics are the core library (engine.hpp and the headers it names), which the native FMU
// links too.  The boundary is crossed once per chunk of steps, with numpy arrays whose shapes are
// documented in noisesel/sim/native.py.  EngineConfig crosses as a dict keyed by its visitor's
// keys; choices cross by name.  This file also gives the engine its threads (OpenMP), which the FMU
// has none of.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <optional>
#include <set>
#include <stdexcept>
#include <tuple>
#include <type_traits>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "engine.hpp"
#include "inputs.hpp"
#include "linalg.hpp"
#include "streams.hpp"

namespace nb = nanobind;
using namespace noisesel;
using Arr = nb::ndarray<double, nb::numpy, nb::c_contig, nb::device::cpu>;
using NpArr = nb::ndarray<nb::numpy, double>;

using namespace nb::literals;

namespace {

// ------------------------------------------------------------------ EngineConfig <-> dict
nb::object as_array(const std::vector<double>& v) {
  auto* data = new std::vector<double>(v);
  nb::capsule owner(data, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
  return nb::cast(NpArr(data->data(), {data->size()}, owner));
}

std::vector<double> flat(const nb::handle& obj) {
  // any numeric array or nested sequence, flattened in C order (numpy does the conversion)
  nb::module_ np = nb::module_::import_("numpy");
  nb::object a = np.attr("ascontiguousarray")(obj, "dtype"_a = "float64").attr("ravel")();
  return nb::cast<std::vector<double>>(a.attr("tolist")());
}

struct FromDict {
  nb::dict d;
  std::vector<Problem>* problems;
  std::set<std::string> seen;
  bool partial = false;  // a missing key keeps its default

  nb::object get(const char* key) {
    if (!d.contains(key)) {
      if (!partial) problems->push_back({key, "missing"});
      return nb::none();
    }
    seen.insert(key);
    return nb::borrow(d[key]);
  }
  void type_error(const char* key, const char* want, const nb::handle& v) {
    problems->push_back({key, std::string("must be ") + want + ", got " +
                                  nb::cast<std::string>(nb::repr(v))});
  }
  void operator()(const char* key, int& x, const char*) {
    nb::object v = get(key);
    if (v.is_none()) return;
    if (nb::isinstance<nb::bool_>(v) || !nb::isinstance<nb::int_>(v)) return type_error(key, "an integer", v);
    try { x = nb::cast<int>(v); } catch (const std::exception&) { type_error(key, "an integer that fits", v); }
  }
  void operator()(const char* key, double& x, const char*) {
    nb::object v = get(key);
    if (v.is_none()) return;
    if (nb::isinstance<nb::bool_>(v) || !(nb::isinstance<nb::float_>(v) || nb::isinstance<nb::int_>(v))) {
      try { x = nb::cast<double>(nb::module_::import_("builtins").attr("float")(v)); return; }
      catch (const std::exception&) { return type_error(key, "a number", v); }
    }
    x = nb::cast<double>(v);
  }
  void operator()(const char* key, bool& x, const char*) {
    nb::object v = get(key);
    if (v.is_none()) return;
    try { x = nb::cast<bool>(nb::module_::import_("builtins").attr("bool")(v)); }
    catch (const std::exception&) { type_error(key, "true or false", v); }
  }
  void operator()(const char* key, std::vector<double>& x, const char*) {
    nb::object v = get(key);
    if (v.is_none()) return;
    try { x = flat(v); } catch (const std::exception&) { type_error(key, "an array of numbers", v); }
  }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, E& e, const char*) {
    nb::object v = get(key);
    if (v.is_none()) return;
    if (!nb::isinstance<nb::str>(v) || !parse_enum(nb::cast<std::string>(v), e)) {
      std::string names;
      for (const char* nm : EnumNames<E>::names) names += std::string(names.empty() ? "" : ", ") + "'" + nm + "'";
      type_error(key, ("one of " + names).c_str(), v);
    }
  }
};

struct ToDict {
  nb::dict d;
  void operator()(const char* key, const int& x, const char*) { d[key] = x; }
  void operator()(const char* key, const double& x, const char*) { d[key] = x; }
  void operator()(const char* key, const bool& x, const char*) { d[key] = x; }
  void operator()(const char* key, const std::vector<double>& x, const char*) { d[key] = as_array(x); }
  template <class E, class = std::enable_if_t<std::is_enum_v<E>>>
  void operator()(const char* key, const E& e, const char*) { d[key] = name_of(e); }
};

[[noreturn]] void raise_problems(const std::vector<Problem>& problems) {
  throw std::invalid_argument(describe(problems));
}

EngineConfig config_from_dict(const nb::dict& d, bool partial = false) {
  EngineConfig c;
  std::vector<Problem> problems;
  FromDict r{d, &problems, {}, partial};
  EngineConfig::visit(c, r);
  for (auto item : d) {
    const std::string key = nb::cast<std::string>(nb::str(item.first));
    if (!r.seen.count(key)) problems.push_back({key, "is not a setting of the engine"});
  }
  if (!problems.empty()) raise_problems(problems);
  return c;
}

nb::list problems_list(const std::vector<Problem>& ps) {
  nb::list out;
  for (const auto& p : ps) out.append(nb::make_tuple(p.key, p.message));
  return out;
}

// ------------------------------------------------------------------ threads
void openmp_for(int n, int threads, const std::function<void(int, int)>& body) {
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int a = 0; a < n; ++a) body(a, omp_get_thread_num());
#else
  (void)threads;
  for (int a = 0; a < n; ++a) body(a, 0);
#endif
}

// ------------------------------------------------------------------ argument checks
void need(const Arr& a, std::initializer_list<size_t> shape, const char* what) {
  bool ok = a.ndim() == shape.size();
  size_t i = 0;
  for (size_t s : shape) ok = ok && a.shape(i++) == s;
  if (!ok) throw std::invalid_argument(std::string(what) + " has the wrong shape");
}

struct Owned {  // a numpy array the binding returns, owning its buffer
  static nb::object make(std::vector<double> v, std::vector<size_t> shape) {
    auto* data = new std::vector<double>(std::move(v));
    nb::capsule owner(data, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
    return nb::cast(NpArr(data->data(), shape.size(), shape.data(), owner));
  }
};

std::vector<double> vec(const Arr& a) { return std::vector<double>(a.data(), a.data() + a.size()); }

// draw(agent, step, out) of d numbers for every step and agent: (steps, agents, d)
template <class Draw>
nb::object draws(const std::vector<uint64_t>& agents, uint64_t step0, long steps, int d, Draw&& draw) {
  if (steps < 0 || d < 0) throw std::invalid_argument("steps and d must be >= 0");
  std::vector<double> out(size_t(steps) * agents.size() * size_t(d));
  for (long k = 0; k < steps; ++k)
    for (size_t a = 0; a < agents.size(); ++a)
      draw(agents[a], step0 + uint64_t(k), &out[(size_t(k) * agents.size() + a) * size_t(d)]);
  return Owned::make(std::move(out), {size_t(steps), agents.size(), size_t(d)});
}

}  // namespace

NB_MODULE(_native, mod) {
  mod.doc() = "noisesel's compiled simulation core (see noisesel/sim/native.py)";

  // ---- the configuration contract
  nb::class_<EngineConfig>(mod, "EngineConfig", "every setting of the core (noisesel/native/config.hpp)")
      .def("__init__", [](EngineConfig* self, const nb::dict& d) { new (self) EngineConfig(config_from_dict(d)); },
           nb::arg("settings"), "from a dict with exactly the visitor's keys (ValueError: every problem)")
      .def_static("partial", [](const nb::dict& d) { return config_from_dict(d, true); }, nb::arg("settings"),
                  "the defaults, with the settings of the dict (ValueError: an unknown key or a wrong type)")
      .def_static("keys", []() {
             std::vector<std::string> out;
             EngineConfig c;
             EngineConfig::visit(c, [&](const char* key, auto&, const char*) { out.emplace_back(key); });
             return out;
           }, "the visitor's keys, in order")
      .def_static("docs", []() {
             nb::dict out;
             EngineConfig c;
             EngineConfig::visit(c, [&](const char* key, auto&, const char* doc) { out[key] = doc; });
             return out;
           })
      .def_static("from_text", [](const std::string& text) {
             EngineConfig c;
             const auto problems = from_text(text, c, "engine settings");
             if (!problems.empty()) raise_problems(problems);
             return c;
           })
      .def("to_dict", [](const EngineConfig& c) {
             ToDict w;
             EngineConfig::visit(c, w);
             return w.d;
           })
      .def("to_text", [](const EngineConfig& c) { return to_text(c); })
      .def("problems", [](const EngineConfig& c, int m) { return problems_list(c.problems(m)); }, nb::arg("m"),
           "every problem of these values for m joints: [(key, message)]")
      .def("set_value", &EngineConfig::set_value, nb::arg("key"), nb::arg("index"), nb::arg("value"),
           "set a setting (entry `index` of a vector one) as an FMU parameter does: '' or why not");

  nb::class_<dyn::Model>(mod, "Model", "a robot model (Pinocchio's text serialization)")
      .def_static("from_text", &dyn::Model::from_text)
      .def_prop_ro("nv", &dyn::Model::nv);

  mod.def("unscented_weights", [](int L, double kappa, double mu, double varsigma) {
    const auto w = unscented_weights(L, kappa, mu, varsigma);
    return std::make_tuple(w.lambda, w.spread, w.weight, w.central_cov);
  }, "eqs. (5)-(6): (lambda, c, W_i, W^c_0)");

  // ---- the scenario's time-driven inputs (inputs.hpp, streams.hpp)
  nb::module_ st = mod.def_submodule("streams", "the random streams and the time-driven inputs (noisesel/sim/streams.py)");
  st.def("block", [](uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step, uint64_t index) {
    const auto w = streams::block(seed, stream, agent, step, index);
    return std::make_tuple(w[0], w[1], w[2], w[3]);
  }, "Philox4x64-10 of counter (index, step, agent, 0) under key (seed, stream): four words");
  st.def("normals", [](uint64_t seed, uint64_t stream, std::vector<uint64_t> agents, uint64_t step0, long steps, int d) {
    return draws(agents, step0, steps, d, [&](uint64_t a, uint64_t k, double* out) {
      streams::normals(seed, stream, a, k, d, out);
    });
  }, "standard normals (steps, agents, d) of steps step0 ...");
  st.def("uniforms", [](uint64_t seed, uint64_t stream, std::vector<uint64_t> agents, uint64_t step0, long steps, int d) {
    return draws(agents, step0, steps, d, [&](uint64_t a, uint64_t k, double* out) {
      streams::uniforms(seed, stream, a, k, d, out);
    });
  }, "uniforms in (0, 1), (steps, agents, d)");
  st.def("gamma", [](double shape, uint64_t seed, uint64_t stream, uint64_t agent, uint64_t step0, long steps, int d) {
    if (!(shape >= 1.0) || steps < 0 || d < 0) throw std::invalid_argument("gamma: shape >= 1, steps and d >= 0");
    std::vector<double> out(size_t(steps) * size_t(d));
    for (long k = 0; k < steps; ++k)
      for (int j = 0; j < d; ++j) out[size_t(k) * size_t(d) + size_t(j)] = streams::gamma(shape, seed, stream, agent, step0 + uint64_t(k), uint64_t(j));
    return Owned::make(std::move(out), {size_t(steps), size_t(d)});
  }, "Gamma(shape, 1) draws (steps, d) of one agent");
  nb::class_<SensorNoise>(st, "SensorNoise", "the readings' errors of the local agents (inputs.hpp)")
      .def(nb::init<const EngineConfig&, int>(), nb::arg("config"), nb::arg("m"))
      .def_prop_ro("n", &SensorNoise::n)
      .def_prop_ro("p", &SensorNoise::p)
      .def("phase", &SensorNoise::phase, nb::arg("k"))
      .def("sample", [](SensorNoise& s, long k) {
        if (k < 0) throw std::invalid_argument("sample: k must be >= 0");
        std::vector<double> out(size_t(s.n()) * size_t(s.p()));
        s.sample(k, out.data());
        return Owned::make(std::move(out), {size_t(s.n()), size_t(s.p())});
      }, nb::arg("k"), "e_k, (n, p)")
      .def("table", [](SensorNoise& s, long k0, long count) {
        if (k0 < 0 || count < 0) throw std::invalid_argument("table: k0 and count must be >= 0");
        const size_t np = size_t(s.n()) * size_t(s.p());
        std::vector<double> out(size_t(count) * np);
        for (long k = 0; k < count; ++k) s.sample(k0 + k, &out[size_t(k) * np]);
        return Owned::make(std::move(out), {size_t(count), size_t(s.n()), size_t(s.p())});
      }, nb::arg("k0"), nb::arg("count"), "e_k0 ... e_(k0+count-1), (count, n, p)");
  nb::class_<ProcessNoise>(st, "ProcessNoise", "the plants' process-noise increments (inputs.hpp)")
      .def(nb::init<const EngineConfig&, int>(), nb::arg("config"), nb::arg("m"))
      .def("table", [](const ProcessNoise& w, int m, long k0, long count) {
        if (k0 < 0 || count < 0) throw std::invalid_argument("table: k0 and count must be >= 0");
        const size_t row = size_t(w.n()) * size_t(2 * m);
        std::vector<double> out(size_t(count) * row, 0.0);
        if (!w.empty())
          for (long k = 0; k < count; ++k) w.sample(k0 + k, &out[size_t(k) * row]);
        return Owned::make(std::move(out), {size_t(count), size_t(w.n()), size_t(2 * m)});
      }, nb::arg("m"), nb::arg("k0"), nb::arg("count"), "w_k0 ... w_(k0+count-1), (count, n, 2m); zeros if none");
  st.def("sinusoid", [](Arr offset, Arr amplitude, Arr frequency, Arr phase, Arr t) {
    const size_t m = offset.size(), T = t.size();
    if (amplitude.size() != m || frequency.size() != m || phase.size() != m)
      throw std::invalid_argument("sinusoid: offset, amplitude, frequency and phase need m values each");
    std::vector<double> out(T * 3 * m);
    for (size_t k = 0; k < T; ++k) {
      double* o = &out[k * 3 * m];
      sinusoid(offset.data(), amplitude.data(), frequency.data(), phase.data(), int(m), t.data()[k], o, o + m, o + 2 * m);
    }
    return Owned::make(std::move(out), {T, 3, m});
  }, "q0, qd0, qdd0 of the sinusoid at the times t: (T, 3, m)");

  // ---- the engine
  nb::class_<Engine>(mod, "Engine")
      .def("__init__", [](Engine* self, std::shared_ptr<const dyn::Model> model, const EngineConfig& cfg,
                          std::shared_ptr<const dyn::Model> plant_model) {
             new (self) Engine(std::move(model), cfg, std::move(plant_model));
             self->set_parallel(openmp_for);
           }, nb::arg("model"), nb::arg("config"), nb::arg("plant_model").none() = nb::none())
      .def("start", [](Engine& e, Arr q0, Arr y0) {
             need(q0, {size_t(e.n()), size_t(e.m())}, "q0");
             need(y0, {size_t(e.n()), size_t(e.p())}, "y0");
             e.start(q0.data(), y0.data());
           })
      .def("run", [](Engine& e, long k1, bool last, int dec, Arr zs, Arr w, Arr lead, Arr rq, Arr rqd, Arr rqh,
                     Arr rqdh, Arr rtau, Arr rnl, Arr rsel, Arr riso, Arr rs, Arr lies, Arr rlinks) {
             const size_t n = size_t(e.n()), m = size_t(e.m()), p = size_t(e.p());
             if (dec < 1 || k1 < e.k()) throw std::invalid_argument("run: bad step range or decimation");
             const size_t K = size_t(k1) + 1, T = size_t(k1) / size_t(dec) + 1;
             if (zs.ndim() != 3 || zs.shape(0) < K + (last ? 0 : 1) || zs.shape(1) != n || zs.shape(2) != p)
               throw std::invalid_argument("zs must have the shape (K+1, n, p)");
             // the last step adds no process noise; every other step k adds w[k]
             if (w.size() > 0 && (w.ndim() != 3 || w.shape(0) < K - (last ? 1 : 0) || w.shape(1) != n ||
                                  w.shape(2) != 2 * m))
               throw std::invalid_argument("w must have the shape (K, n, 2m) or be empty");
             if (lead.ndim() != 3 || lead.shape(0) < K || lead.shape(1) != 3 || lead.shape(2) != m)
               throw std::invalid_argument("lead must have the shape (K+1, 3, m)");
             for (const Arr* r : {&rq, &rqd, &rqh, &rqdh, &rtau, &rnl, &rsel, &riso, &rs})
               if (r->ndim() != 3 || r->shape(0) < T || r->shape(1) != n || r->shape(2) != m)
                 throw std::invalid_argument("the records must have the shape (T, n, m)");
             if (lies.size() > 0 && (lies.ndim() != 3 || lies.shape(0) < K || lies.shape(1) != n ||
                                     lies.shape(2) != 2 * m))
               throw std::invalid_argument("lies must have the shape (K+1, n, 2m) or be empty");
             if (rlinks.size() > 0 && (rlinks.ndim() != 3 || rlinks.shape(0) < T || rlinks.shape(1) != n ||
                                       rlinks.shape(2) != size_t(e.n_net())))
               throw std::invalid_argument("links must have the shape (T, n, n_net) or be empty");
             const Engine::Record rec{rq.data(), rqd.data(), rqh.data(), rqdh.data(), rtau.data(), rnl.data(),
                                      rsel.data(), riso.data(), rs.data(), rlinks.size() > 0 ? rlinks.data() : nullptr};
             nb::gil_scoped_release release;
             return e.run(k1, last, dec, zs.data(), w.size() > 0 ? w.data() : nullptr, lead.data(), rec,
                          lies.size() > 0 ? lies.data() : nullptr);
           })
      .def("filter_steps", [](Engine& e, Arr ys) {
             if (ys.ndim() != 3 || ys.shape(1) != size_t(e.n()) || ys.shape(2) != size_t(e.p()))
               throw std::invalid_argument("ys must have the shape (steps, n, p)");
             nb::gil_scoped_release release;
             return e.filter_steps(ys.data(), long(ys.shape(0)));
           }, "the filters alone over ys (steps, n, p), torque held (for noisesel bench); 0 or a failure kind")
      .def("get", [](Engine& e, const std::string& name) {
             auto* a = e.array(name);
             if (!a) throw std::invalid_argument("the engine has no state array " + name);
             return Owned::make(*a, {a->size()});
           }, "a copy of a state array (flat), by its name in Engine::state_fields")
      .def("set", [](Engine& e, const std::string& name, Arr value) {
             auto* a = e.array(name);
             if (!a) throw std::invalid_argument("the engine has no state array " + name);
             if (value.size() != a->size()) throw std::invalid_argument(name + " has " + std::to_string(a->size()) +
                                                                        " entries");
             std::copy(value.data(), value.data() + value.size(), a->begin());
           })
      .def("received_selection", [](Engine& e, int s) {
             if (s < 0 || s >= e.topology().S) throw std::invalid_argument("no such phase");
             std::vector<double> out(size_t(e.n_net()) * e.m());
             e.received_selection(s, out.data());
             return Owned::make(std::move(out), {size_t(e.n_net()), size_t(e.m())});
           }, "diag Omega_j as received in phase s, (n_net, m)")
      .def("events", [](Engine& e) {
             std::vector<std::tuple<std::string, int, double, double>> out;
             for (const auto& ev : e.events().list()) out.emplace_back(name_of(ev.kind), ev.agent, ev.t, ev.value);
             return out;
           })
      .def("clear_events", [](Engine& e) { e.events().clear(); })
      .def("cuts", [](Engine& e) {
             std::vector<std::tuple<long, int, std::vector<int>>> out;
             for (auto& c : e.cuts()) out.emplace_back(c.k, c.joint, c.agents);
             e.cuts().clear();
             return out;
           }, "the selection's Assumption 2 changes since the last call: (step, joint, cut-off agents)")
      .def_prop_ro("k", &Engine::k)
      .def_prop_ro("n", &Engine::n)
      .def_prop_ro("m", &Engine::m)
      .def_prop_ro("p", &Engine::p);

  mod.def("bench_dynamics", [](std::shared_ptr<const dyn::Model> model, long iters) {
    nb::gil_scoped_release release;
    const auto t = dyn::time_calls(model, iters);
    return std::make_tuple(t.aba, t.rnea, t.minv);
  }, "us per call of the dynamics the step makes: aba, rnea, computeMinverse (random states, one Data)");
  mod.def("threads_available", []() {
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
  });

  // ---- the kernels, one by one, for the twin tests against noisesel/model/kernels.py (tests/test_native.py)
  nb::module_ k = mod.def_submodule("kernels", "the core's kernels on single inputs (for identity tests)");
  k.def("cholesky", [](Arr P) {
    const int L = int(P.shape(0));
    std::vector<double> S(size_t(L) * L, 0.0);
    const bool ok = cholesky(P.data(), S.data(), L);
    return nb::make_tuple(ok, Owned::make(std::move(S), {size_t(L), size_t(L)}));
  });
  k.def("spd_solve", [](Arr A, Arr B) {
    const int p = int(A.shape(0)), L = int(B.shape(1));
    std::vector<double> G(size_t(p) * p, 0.0), X(size_t(p) * L, 0.0);
    const bool ok = spd_solve(A.data(), B.data(), G.data(), X.data(), p, L);
    return nb::make_tuple(ok, Owned::make(std::move(X), {size_t(p), size_t(L)}));
  });
  k.def("tria", [](Arr G) {
    const int r = int(G.shape(0)), c = int(G.shape(1));
    std::vector<double> out = vec(G), v(size_t(c), 0.0);
    tria(out.data(), r, c, v.data());
    return Owned::make(std::move(out), {size_t(r), size_t(c)});
  });
  k.def("linear_flow", [](Arr mean, Arr S, Arr Vd, double tau) {
    const int L = int(mean.shape(0));
    std::vector<double> mo = vec(mean), so = vec(S), G(size_t(L) * 2 * L), v(size_t(2 * L));
    linear_flow(mo.data(), so.data(), Vd.data(), tau, L, G.data(), v.data());
    return nb::make_tuple(Owned::make(std::move(mo), {size_t(L)}), Owned::make(std::move(so), {size_t(L), size_t(L)}));
  });
  k.def("sqrt_rate", [](Arr S, Arr dP) {
    const int L = int(S.shape(0));
    std::vector<double> dS(size_t(L) * L), Y(size_t(L) * L), M(size_t(L) * L);
    sqrt_rate(S.data(), dP.data(), dS.data(), L, Y.data(), M.data());
    return Owned::make(std::move(dS), {size_t(L), size_t(L)});
  });
  k.def("select_weights", [](const std::string& kind, Arr xi, Arr nl, std::vector<int> cols, Arr omega_row,
                             std::optional<Arr> readmit) {
    SelectionKind sk{};
    if (!parse_enum(kind, sk)) throw std::invalid_argument("unknown selection kind " + kind);
    const int m = int(xi.shape(0));
    std::vector<double> out = vec(omega_row);
    select_weights(sk, xi.data(), readmit ? readmit->data() : nullptr, m, nl.data(), m, cols.data(), int(cols.size()),
                   out.data());
    return Owned::make(std::move(out), {size_t(omega_row.shape(0)), size_t(m)});
  }, nb::arg("kind"), nb::arg("xi"), nb::arg("nl"), nb::arg("cols"), nb::arg("omega_row"), nb::arg("readmit") = nb::none(),
     "eq. (16) for one receiver: nl (n_net, m), the senders it hears, its held weights (n_net, m); "
     "readmit (m): hysteresis");
  k.def("ntsm_law", [](const EngineConfig& cfg, int i, Arr Arow, Arr omega_row, Arr msg_q, Arr msg_qd, Arr nb_qdd,
                       Arr q, Arr qd, Arr qdd_var, double b, Arr lead) {
    const int m = int(q.shape(0)), n_net = int(Arow.shape(0));
    std::vector<int> cols;
    for (int j = 0; j < n_net; ++j)
      if (Arow.data()[j] != 0.0) cols.push_back(j);
    const LawSettings ls(cfg);
    LawInputs in{Arow.data(), cols.data(), int(cols.size()), omega_row.data(), msg_q.data(), msg_qd.data(),
                 nb_qdd.data(), q.data(), qd.data(), qdd_var.data(), b, lead.data(), cfg.controller_alpha.at(size_t(i)),
                 cfg.controller_beta.at(size_t(i)), cfg.controller_kappa.at(size_t(i))};
    std::vector<double> acc(static_cast<size_t>(m)), s(static_cast<size_t>(m));
    ntsm_law(ls, m, in, acc.data(), s.data());
    return nb::make_tuple(Owned::make(std::move(acc), {size_t(m)}), Owned::make(std::move(s), {size_t(m)}));
  }, "eqs. (18)-(21) for receiver i of cfg: (D^-1 u, s)");
  k.def("predict", [](std::shared_ptr<const dyn::Model> model, const EngineConfig& cfg, Arr mean, Arr cov, Arr tau,
                      Arr V, double t) {
    // one agent's prediction over h (eqs. 8-9): (mean, cov, qdd_hat, qdd_var), or None if not finite
    cfg.validate(model->nv());
    const Filter f(cfg, model->nv());
    dyn::Data d(model);
    Scratch sc;
    sc.resize(f.m, f.L, f.N, f.tab.stages(), cfg.plant_tableau.stages());
    Events ev;
    std::vector<double> mo = vec(mean), co = vec(cov), qh(size_t(f.m)), qv(size_t(f.m));
    const AgentFilter af{mo.data(), co.data(), tau.data(), V.data(), qh.data(), qv.data(), 0};
    const bool ok = with_size(f.m, [&](auto M) { return predict<decltype(M)::value>(f, d, sc, ev, af, t); });
    if (!ok) return nb::object(nb::none());
    const size_t L = size_t(f.L), m = size_t(f.m);
    return nb::object(nb::make_tuple(Owned::make(std::move(mo), {L}), Owned::make(std::move(co), {L, L}),
                                     Owned::make(std::move(qh), {m}), Owned::make(std::move(qv), {m}), ev.list().size()));
  }, "one agent's CD-UKF prediction over the sensor period (ukf.CDUKF.predict)");
  k.def("update", [](int m, const EngineConfig& cfg, Arr mean, Arr cov, Arr y, Arr R) {
    // one agent's update: (mean, cov, innovation, correction, hph), or None when singular
    const Filter f(cfg, m);
    Scratch sc;
    sc.resize(f.m, f.L, f.N, f.tab.stages(), 1);
    const size_t L = size_t(f.L), p = size_t(f.p);
    std::vector<double> mo = vec(mean), co = vec(cov), inn(p), cor(L), hph(p);
    bool ok = false;
    if (f.sqrt_form) ok = sqrt_update(f, sc, mo.data(), co.data(), y.data(), R.data(), inn.data(), cor.data(), hph.data());
    else
      ok = with_size(m, [&](auto M) {
        constexpr int M_ = decltype(M)::value;
        return f.p == f.L ? update<M_, 2 * M_>(f, sc, mo.data(), co.data(), y.data(), R.data(), inn.data(), cor.data(),
                                               hph.data())
                          : update<M_, M_>(f, sc, mo.data(), co.data(), y.data(), R.data(), inn.data(), cor.data(),
                                           hph.data());
      });
    if (!ok) return nb::object(nb::none());
    return nb::object(nb::make_tuple(Owned::make(std::move(mo), {L}), Owned::make(std::move(co), {L, L}),
                                     Owned::make(std::move(inn), {p}), Owned::make(std::move(cor), {L}),
                                     Owned::make(std::move(hph), {p})));
  }, "one agent's measurement update (kernels.linear_update / kernels.sqrt_update)");
  k.def("plant_step", [](std::shared_ptr<const dyn::Model> model, const EngineConfig& cfg, Arr q, Arr v, Arr tau) {
    const int m = model->nv();
    const PlantSettings ps(cfg.plant_tableau, cfg.simulation_plant_substeps, cfg.sensor_period);
    dyn::Data d(model);
    Scratch sc;
    sc.resize(m, 2 * m, 4 * m + 1, 1, ps.tab.stages());
    std::vector<double> qo = vec(q), vo = vec(v);
    with_size(m, [&](auto M) { plant_step<decltype(M)::value>(ps, d, sc, qo.data(), vo.data(), tau.data(), m); });
    return nb::make_tuple(Owned::make(std::move(qo), {size_t(m)}), Owned::make(std::move(vo), {size_t(m)}));
  }, "one plant over the sensor period, the torque held (plant.Plant.step)");
  k.def("iw_run", [](const EngineConfig& cfg, Arr prior, bool derived, Arr samples, Arr biases) {
    // the estimator over samples (T, n, d) with biases (T, n, d): its estimate after each, (T, n, d)
    const int T = int(samples.shape(0)), n = int(samples.shape(1)), d = int(samples.shape(2));
    IW iw;
    iw.configure(cfg, n, d, vec(prior), derived);
    iw.bias_correction = cfg.estimator_bias_correction;
    std::vector<double> out(size_t(T) * n * d);
    for (int t = 0; t < T; ++t) {
      iw.step(samples.data() + size_t(t) * n * d, biases.data() + size_t(t) * n * d);
      iw.estimate(out.data() + size_t(t) * n * d);
    }
    return Owned::make(std::move(out), {size_t(T), size_t(n), size_t(d)});
  }, "the inverse-Wishart estimator of cfg (eqs. 11-15) over a sample sequence");
}
