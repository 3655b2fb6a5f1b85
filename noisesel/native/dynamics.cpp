// Pinocchio's algorithms for the core (dynamics.hpp).
//
// ABA and RNEA are called with Eigen::Ref arguments, the types that the libpinocchio_default library
// instantiates (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION makes them extern templates), and M^-1 with
// the form it instantiates (after ABA): this file compiles none of Pinocchio's algorithms and runs
// the library's, as the pin bindings do.
#include "dynamics_impl.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <chrono>
#include <cstdio>
#include <vector>

namespace noisesel::dyn {

Model::Model(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Model::~Model() = default;
int Model::nv() const { return impl_->model.nv; }

Data::Data(std::shared_ptr<const Model> model)
    : model_(std::move(model)), impl_(std::make_unique<Impl>(model_->impl().model)) {}
Data::~Data() = default;
Data::Data(Data&&) noexcept = default;
Data& Data::operator=(Data&&) noexcept = default;

using CRef = Eigen::Ref<const Eigen::VectorXd>;

void aba(Data& d, const double* q, const double* v, const double* tau, double* ddq) {
  Data::Impl& w = d.impl();
  load(w.q, q);
  load(w.v, v);
  load(w.x, tau);
  pinocchio::aba(d.model().impl().model, w.data, CRef(w.q), CRef(w.v), CRef(w.x), pinocchio::Convention::WORLD);
  for (Eigen::Index i = 0; i < w.q.size(); ++i) ddq[i] = w.data.ddq[i];
}

void rnea(Data& d, const double* q, const double* v, const double* a, double* tau) {
  Data::Impl& w = d.impl();
  load(w.q, q);
  load(w.v, v);
  load(w.x, a);
  pinocchio::rnea(d.model().impl().model, w.data, CRef(w.q), CRef(w.v), CRef(w.x));
  for (Eigen::Index i = 0; i < w.q.size(); ++i) tau[i] = w.data.tau[i];
}

void nle(Data& d, const double* q, const double* v, double* out) {
  Data::Impl& w = d.impl();
  load(w.q, q);
  load(w.v, v);
  pinocchio::rnea(d.model().impl().model, w.data, CRef(w.q), CRef(w.v), CRef(w.zero));
  for (Eigen::Index i = 0; i < w.q.size(); ++i) out[i] = w.data.tau[i];
}

void minv_after_aba(Data& d, double* Minv) {
  Data::Impl& w = d.impl();
  pinocchio::computeMinverse(d.model().impl().model, w.data);
  const Eigen::Index m = w.q.size();
  for (Eigen::Index r = 0; r < m; ++r)
    for (Eigen::Index c = 0; c < m; ++c) Minv[r * m + c] = c >= r ? w.data.Minv(r, c) : w.data.Minv(c, r);
}

CallTimes time_calls(const std::shared_ptr<const Model>& model, long iters) {
  // random states from a fixed LCG, one Data, as the step calls them
  Data d(model);
  const int m = model->nv();
  std::vector<std::vector<double>> q(64, std::vector<double>(m)), v = q, t = q;
  std::vector<double> out(size_t(m) * m);
  unsigned s = 12345u;
  auto rnd = [&s]() { s = s * 1664525u + 1013904223u; return double(s) / 4294967296.0 - 0.5; };
  for (int i = 0; i < 64; ++i)
    for (int k = 0; k < m; ++k) { q[i][k] = rnd(); v[i][k] = rnd(); t[i][k] = rnd(); }
  double sink = 0.0;
  auto time = [&](auto&& fn) {
    const auto t0 = std::chrono::steady_clock::now();
    for (long it = 0; it < iters; ++it) fn(int(it & 63));
    const auto t1 = std::chrono::steady_clock::now();
    return std::chrono::duration<double, std::micro>(t1 - t0).count() / double(iters);
  };
  CallTimes ct{};
  ct.aba = time([&](int i) { aba(d, q[i].data(), v[i].data(), t[i].data(), out.data()); sink += out[0]; });
  ct.rnea = time([&](int i) { rnea(d, q[i].data(), v[i].data(), t[i].data(), out.data()); sink += out[0]; });
  aba(d, q[0].data(), v[0].data(), t[0].data(), out.data());
  ct.minv = time([&](int) { minv_after_aba(d, out.data()); sink += out[0]; });
  if (sink == 12345.678) std::printf(" ");
  return ct;
}

}  // namespace noisesel::dyn
