// The hot kernels at 3 joints (ukf.hpp, plant.hpp): one joint count per translation unit, so that the
// build's cores share them.
#include "plant_impl.hpp"
#include "ukf_impl.hpp"

namespace noisesel {
NOISESEL_INSTANTIATE_KERNELS(3, NOISESEL_WITH)
}  // namespace noisesel
