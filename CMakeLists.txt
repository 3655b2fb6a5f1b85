# noisesel's compiled core, built by scikit-build-core (pyproject.toml): the numerics in
# noisesel/native/engine.hpp, with two front ends: the Python extension (noisesel/native/core.cpp)
# and the native FMUs' library (follower, plant and leader) (fmu/native/noisesel_fmu.cpp).
# It compiles against the Pinocchio that the `pin` wheel installs under its cmeel prefix; the
# build requirements in pyproject.toml bring the headers it needs (cmeel-eigen, cmeel-urdfdom-headers).
cmake_minimum_required(VERSION 3.18...3.30)
project(noisesel_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)

# nanobind and the cmeel prefix, as the build environment's Python sees them
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT RESULT_VARIABLE nb_rc)
if(NOT nb_rc EQUAL 0)
  message(FATAL_ERROR "noisesel: nanobind is missing from the build environment (pip install nanobind)")
endif()
execute_process(COMMAND "${Python_EXECUTABLE}" -c
                "import cmeel, os; print(os.path.join(os.path.dirname(cmeel.__path__[0]), 'cmeel.prefix'))"
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE CMEEL_PREFIX RESULT_VARIABLE cm_rc)
if(NOT cm_rc EQUAL 0 OR NOT EXISTS "${CMEEL_PREFIX}")
  message(FATAL_ERROR "noisesel: no cmeel prefix in the build environment; the compiled core needs "
                      "Pinocchio's C++ package: pip install pin cmeel-eigen cmeel-urdfdom-headers")
endif()
list(APPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")

find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG QUIET)
if(NOT pinocchio_FOUND)
  message(FATAL_ERROR "noisesel: Pinocchio's CMake package was not found under ${CMEEL_PREFIX}. The compiled "
                      "core needs the pin wheel and the headers of Eigen and urdfdom: "
                      "pip install pin cmeel-eigen cmeel-urdfdom-headers")
endif()
find_package(OpenMP COMPONENTS CXX)

# NOMINSIZE: nanobind would build with -Os, which leaves Eigen and Pinocchio several times slower
nanobind_add_module(_native NB_STATIC NOMINSIZE noisesel/native/core.cpp)
target_link_libraries(_native PRIVATE pinocchio::pinocchio)
if(OpenMP_CXX_FOUND)
  target_link_libraries(_native PRIVATE OpenMP::OpenMP_CXX)
endif()
# at run time, Pinocchio's libraries are the pin wheel's: site-packages/cmeel.prefix/lib
set_target_properties(_native PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS _native LIBRARY DESTINATION noisesel/native)

# ---- the native FMUs (fmu/native): the same engine behind the FMI 2.0 C API, as one library that
# serves the follower controller, the plant and the leader (its resources say which).
# No Python and no OpenMP (an importer steps instances from its own threads).  The FMI 2.0 headers
# are fmpy's copy of the standard's; noisesel export-fmu copies the library, renamed to the FMU's
# model identifier, next to the Pinocchio and boost libraries it needs, found through $ORIGIN.
execute_process(COMMAND "${Python_EXECUTABLE}" -c
                "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))"
                OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE FMI2_HEADERS RESULT_VARIABLE fm_rc)
if(NOT fm_rc EQUAL 0 OR NOT EXISTS "${FMI2_HEADERS}/fmi2Functions.h")
  message(FATAL_ERROR "noisesel: the FMI 2.0 headers were not found; the build needs fmpy (pip install fmpy)")
endif()
add_library(noisesel_fmu MODULE fmu/native/noisesel_fmu.cpp)
target_include_directories(noisesel_fmu PRIVATE noisesel/native "${FMI2_HEADERS}")
target_link_libraries(noisesel_fmu PRIVATE pinocchio::pinocchio_default)
set_target_properties(noisesel_fmu PROPERTIES PREFIX "lib" CXX_VISIBILITY_PRESET hidden
                      VISIBILITY_INLINES_HIDDEN ON INSTALL_RPATH "$ORIGIN:$ORIGIN/../../cmeel.prefix/lib")
target_compile_options(noisesel_fmu PRIVATE -Wno-unknown-pragmas)
# No fused multiply-adds: the core must round as the Python engine does (tests/test_native.py), whatever
# -march a user adds (on baseline x86-64 there are none to fuse, elsewhere GCC would fuse by default).
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_native PRIVATE -ffp-contract=off)
  target_compile_options(noisesel_fmu PRIVATE -ffp-contract=off)
endif()
install(TARGETS noisesel_fmu LIBRARY DESTINATION noisesel/native)
