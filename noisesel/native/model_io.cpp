// A model from Pinocchio's text serialization: the one translation unit with boost serialization.
#include "dynamics_impl.hpp"

#include <pinocchio/serialization.hpp>

#include <stdexcept>

namespace noisesel::dyn {

std::shared_ptr<const Model> Model::from_text(const std::string& text) {
  auto impl = std::make_unique<Impl>();
  try {
    impl->model.loadFromString(text);
  } catch (const std::exception& ex) {
    throw std::invalid_argument(std::string("not a Pinocchio model serialization: ") + ex.what());
  }
  return std::shared_ptr<const Model>(new Model(std::move(impl)));
}

}  // namespace noisesel::dyn
