// The robot's rigid-body dynamics for the core: Pinocchio's algorithms behind a narrow interface.
//
// As in Pinocchio, an immutable Model and a reusable Data workspace (one per thread), with the
// algorithms as free functions.  Only dynamics.cpp and model_io.cpp include Pinocchio, so the rest
// of the core compiles without its templates, and each algorithm is instantiated once per build.
// Nothing here re-implements rigid-body dynamics.
//
// Arrays are contiguous doubles of the model's nv (m) entries; Minv is (m, m) row-major.
#pragma once

#include <memory>
#include <string>

namespace noisesel::dyn {

class Model {
 public:
  // Pinocchio's text serialization of a (reduced) model, as RobotModel.model.saveToString() writes it
  static std::shared_ptr<const Model> from_text(const std::string& text);
  ~Model();
  int nv() const;
  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  explicit Model(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

class Data {
 public:
  explicit Data(std::shared_ptr<const Model> model);
  ~Data();
  Data(Data&&) noexcept;
  Data& operator=(Data&&) noexcept;
  const Model& model() const { return *model_; }
  struct Impl;
  Impl& impl() { return *impl_; }

 private:
  std::shared_ptr<const Model> model_;
  std::unique_ptr<Impl> impl_;
};

// forward dynamics, ddq = M^-1 (tau - C qd - g): pinocchio::aba in the WORLD convention (as abaInParallel)
void aba(Data& d, const double* q, const double* v, const double* tau, double* ddq);
// inverse dynamics, tau = M a + C qd + g: pinocchio::rnea
void rnea(Data& d, const double* q, const double* v, const double* a, double* tau);
// nonlinear effects, C qd + g: pinocchio::rnea with a = 0
void nle(Data& d, const double* q, const double* v, double* out);
// M^-1 at the q of the last aba on d: pinocchio::computeMinverse(model, data), which reuses ABA's
// articulated inertias, its upper triangle as computed and mirrored into the lower one.  Bit for bit
// computeMinverse(model, data, q) (RobotModel.inverse_mass_matrix; tests/test_native_contract.py).
void minv_after_aba(Data& d, double* Minv);

// micro-benchmark of the three calls the step makes (noisesel bench): us per call of aba, rnea and
// minv_after_aba
struct CallTimes { double aba, rnea, minv; };
CallTimes time_calls(const std::shared_ptr<const Model>& model, long iters);

}  // namespace noisesel::dyn
