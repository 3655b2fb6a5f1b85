// M^-1(q) for the core (dynamics.hpp): pinocchio::computeMinverse, which libpinocchio_default does not
// instantiate for a configuration argument; this translation unit does, once.
#include "dynamics_impl.hpp"

#include <pinocchio/algorithm/aba.hpp>

namespace noisesel::dyn {

void minv(Data& d, const double* q, double* Minv) {
  Data::Impl& w = d.impl();
  load(w.q, q);
  pinocchio::computeMinverse(d.model().impl().model, w.data, w.q);
  const Eigen::Index m = w.q.size();
  for (Eigen::Index r = 0; r < m; ++r)
    for (Eigen::Index c = 0; c < m; ++c) Minv[r * m + c] = c >= r ? w.data.Minv(r, c) : w.data.Minv(c, r);
}

}  // namespace noisesel::dyn
