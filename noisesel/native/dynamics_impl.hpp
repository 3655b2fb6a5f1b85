// Private to dynamics.cpp and model_io.cpp: what the opaque Model and Data hold.
#pragma once

#include <pinocchio/multibody.hpp>

#include <Eigen/Core>

#include "dynamics.hpp"

namespace noisesel::dyn {

struct Model::Impl {
  pinocchio::Model model;
};

struct Data::Impl {
  explicit Impl(const pinocchio::Model& m)
      : data(m), q(m.nv), v(m.nv), x(m.nv), zero(Eigen::VectorXd::Zero(m.nv)) {}
  pinocchio::Data data;
  // the arguments, copied into vectors of the types the algorithms were always called with
  Eigen::VectorXd q, v, x, zero;
};

// the caller's m doubles into a workspace vector
inline void load(Eigen::VectorXd& dst, const double* src) {
  for (Eigen::Index i = 0; i < dst.size(); ++i) dst[i] = src[i];
}

}  // namespace noisesel::dyn
