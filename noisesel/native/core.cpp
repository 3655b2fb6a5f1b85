// noisesel's compiled core as a Python extension module (nanobind): the bindings only.
//
// The numerics are in engine.hpp, which the native FMU (fmu/native/noisesel_fmu.cpp) includes too.
// The boundary is crossed once per chunk of steps, with numpy arrays whose shapes are documented
// in noisesel/native/engine.py.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <chrono>
#include <stdexcept>
#include <cstdio>
#include <tuple>

#include "engine.hpp"

namespace nb = nanobind;
using noisesel::Engine;
using noisesel::IW;
using noisesel::Vec;
using Arr = nb::ndarray<double, nb::numpy, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<int64_t, nb::numpy, nb::c_contig, nb::device::cpu>;

// ------------------------------------------------------------------ bindings
static std::vector<double> vec(Arr a) { return std::vector<double>(a.data(), a.data() + a.size()); }

NB_MODULE(_native, mod) {
  mod.doc() = "noisesel's compiled simulation core (see noisesel/native/__init__.py)";
  nb::class_<Engine>(mod, "Engine")
      .def(nb::init<const std::string&, int, int, int, int>(), nb::arg("model"), nb::arg("n"), nb::arg("m"),
           nb::arg("p"), nb::arg("threads"))
      .def("set_filter",
           [](Engine& e, double c, double w, double wc0, std::vector<std::vector<double>> a, std::vector<double> b,
              int substeps, double h, double ivv, Arr V0) {
             e.c = c; e.w = w; e.wc0 = wc0; e.a_tab = a; e.b_tab = b; e.stages = int(b.size());
             e.substeps = substeps; e.h = h; e.ivv = ivv; e.V0 = vec(V0);
           })
      .def("set_noise",
           [](Engine& e, bool which_V, int memory, double lam, double p, double floor_, bool bias_corr, int N,
              Arr prior) {
             IW& iw = which_V ? e.iwV : e.iwR;
             iw.memory = memory; iw.lam = lam; iw.p = p; iw.floor_ = floor_; iw.bias_correction = bias_corr;
             iw.N = std::max(1, N); iw.n = e.n; iw.d = int(prior.shape(1));
             iw.prior = vec(prior);
             iw.scale = iw.prior;
             iw.shape.assign(e.n, 0.0);
             iw.bias.assign(size_t(e.n) * iw.d, 0.0);
             iw.ring.assign(memory == 1 ? size_t(iw.N) * e.n * iw.d : 0, 0.0);
             iw.ring_bias = iw.ring;
             iw.head = 0; iw.filled = 0;
             if (which_V) e.estimate_V = true;
           })
      .def("set_prior_shape", [](Engine& e, bool which_V, double s) {
             IW& iw = which_V ? e.iwV : e.iwR;
             std::fill(iw.shape.begin(), iw.shape.end(), s);
           })
      .def("set_selection", [](Engine& e, int kind, int every, Arr xi) { e.sel_kind = kind; e.sel_every = every;
             e.xi = vec(xi); })
      .def("set_controller",
           [](Engine& e, Arr alpha, Arr beta, Arr kappa, int bae_mode, double bae_scale, double phi, bool fallback_all,
              double ff_gain) {
             e.alpha = vec(alpha); e.beta = vec(beta); e.kappa = vec(kappa); e.bae_mode = bae_mode;
             e.bae_scale = bae_scale; e.phi = phi; e.fallback_all = fallback_all; e.ff_gain = ff_gain;
           })
      .def("set_plant", [](Engine& e, std::vector<std::vector<double>> a, std::vector<double> b, int substeps,
                           bool transmit_q_meas, bool transmit_qd_meas, bool self_meas, Arr b_lead) {
             e.pa_tab = a; e.pb_tab = b; e.p_stages = int(b.size()); e.p_substeps = substeps;
             e.transmit_q_meas = transmit_q_meas; e.transmit_qd_meas = transmit_qd_meas; e.self_meas = self_meas;
             e.b_lead = vec(b_lead);
           })
      .def("set_plant_model", &Engine::set_plant_model, nb::arg("model"),
           "the plants' model (Pinocchio's serialization), when it is not the followers' (model mismatch)")
      .def_rw("message_delay", &Engine::message_delay, "simulation.message_delay, in steps")
      .def_rw("torque_delay", &Engine::torque_delay, "simulation.exchange = 'jacobi': the plants apply the torque "
              "of the previous step")
      .def("start", [](Engine& e, Arr q0, Arr y0) { e.start(q0.data(), y0.data()); })
      .def("run",
           [](Engine& e, long k1, bool last, int dec, Arr zs, Arr w, Arr lead, IArr gphase, Arr adj, Arr t_all,
              Arr rq, Arr rqd, Arr rqh, Arr rqdh, Arr rtau, Arr rnl, Arr rsel, Arr rs) {
             const Engine::Record rec{rq.data(), rqd.data(), rqh.data(), rqdh.data(), rtau.data(), rnl.data(),
                                      rsel.data(), rs.data()};
             nb::gil_scoped_release release;
             if (adj.ndim() != 3 || adj.shape(1) != size_t(e.n) || adj.shape(2) != size_t(e.n))
               throw std::invalid_argument("adj must have the shape (phases, n, n)");
             auto r = e.run(k1, last, dec, zs.data(), w.size() > 0 ? w.data() : nullptr, lead.data(),
                            gphase.data(), adj.data(), int(adj.shape(0)), t_all.data(), rec);
             return std::make_tuple(r.first, r.second);
           })
      .def("filter_steps", [](Engine& e, Arr ys) {
             if (ys.ndim() != 3 || ys.shape(1) != size_t(e.n) || ys.shape(2) != size_t(e.p))
               throw std::invalid_argument("ys must have the shape (steps, n, p)");
             nb::gil_scoped_release release;
             return e.filter_steps(ys.data(), long(ys.shape(0)));
           }, "the filters alone over ys (steps, n, p), torque held (for noisesel bench); 0 or a failure kind")
      .def("state", [](Engine& e, Arr q, Arr v, Arr tau) {
             std::copy(e.q.begin(), e.q.end(), q.data()); std::copy(e.v.begin(), e.v.end(), v.data());
             std::copy(e.tau.begin(), e.tau.end(), tau.data());
           })
      .def("events", [](Engine& e) {
             std::vector<std::tuple<int, int, double, double>> out;
             for (auto& ev : e.events) out.emplace_back(ev.kind, ev.agent, ev.t, ev.value);
             return out;
           })
      .def("clear_events", [](Engine& e) { e.events.clear(); })
      .def("cuts", [](Engine& e) {
             std::vector<std::tuple<long, int, std::vector<int>>> out;
             for (auto& c : e.cuts) out.emplace_back(c.k, c.joint, c.agents);
             e.cuts.clear();
             return out;
           }, "the selection's Assumption 2 changes since the last call: (step, joint, cut-off agents)")
      .def_prop_ro("k", [](Engine& e) { return e.k; })
      .def_rw("shared_q", &Engine::shared_q)
      .def_rw("sqrt_form", &Engine::sqrt_form);
  mod.def("bench_dynamics", [](const std::string& model_text, long iters) {
    // µs per call of the dynamics the step makes: aba, rnea, computeMinverse (random states, one Data)
    pinocchio::Model model;
    model.loadFromString(model_text);
    pinocchio::Data d(model);
    const int m = model.nv;
    std::vector<Vec> q(64, Vec(m)), v(64, Vec(m)), t(64, Vec(m));
    unsigned s = 12345u;
    auto rnd = [&s]() { s = s * 1664525u + 1013904223u; return double(s) / 4294967296.0 - 0.5; };
    for (int i = 0; i < 64; ++i)
      for (int k = 0; k < m; ++k) { q[i][k] = rnd(); v[i][k] = rnd(); t[i][k] = rnd(); }
    double sink = 0.0;
    auto time = [&](auto&& fn) {
      auto t0 = std::chrono::steady_clock::now();
      for (long it = 0; it < iters; ++it) fn(int(it & 63));
      auto t1 = std::chrono::steady_clock::now();
      return std::chrono::duration<double, std::micro>(t1 - t0).count() / double(iters);
    };
    const double us_aba = time([&](int i) { pinocchio::aba(model, d, q[i], v[i], t[i], pinocchio::Convention::WORLD); sink += d.ddq[0]; });
    const double us_rnea = time([&](int i) { pinocchio::rnea(model, d, q[i], v[i], t[i]); sink += d.tau[0]; });
    const double us_minv = time([&](int i) { pinocchio::computeMinverse(model, d, q[i]); sink += d.Minv(0, 0); });
    if (sink == 12345.678) std::printf(" ");
    return std::make_tuple(us_aba, us_rnea, us_minv);
  });
  mod.def("threads_available", []() {
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
  });
}
