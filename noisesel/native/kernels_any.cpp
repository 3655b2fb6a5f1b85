// The hot kernels with the joint count given at run time (ukf.hpp, plant.hpp): M = 0, where the
// update's two measured-channel counts are one instantiation.
#include "plant_impl.hpp"
#include "ukf_impl.hpp"

namespace noisesel {
NOISESEL_INSTANTIATE_KERNELS(0, NOISESEL_WITHOUT)
}  // namespace noisesel
