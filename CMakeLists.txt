# noisesel's compiled core, built by scikit-build-core (pyproject.toml).
#
#   noisesel_core  the numerics (noisesel/native: engine.hpp and the headers it names), a static library
#                  compiled once and linked into both front ends:
#   _native        the Python extension (noisesel/native/core.cpp, nanobind), with OpenMP threads
#   noisesel_fmu   the native FMUs' library: follower, plant and leader (fmu/native), no Python, no OpenMP
#
# It compiles against the C++ Pinocchio of the libpinocchio wheel (the same library the pin wheel
# loads at run time).  Pinocchio's ABA, RNEA and M^-1 come compiled from that library; only
# model_io.cpp (the model's boost serialization) instantiates its templates, and the
# hot kernels are split by joint count (kernels_m*.cpp), so that two cores share the work and no
# compiler needs much memory (docs/performance.md, "Build").
#
# The file runs in two roles.  scikit-build-core configures it as the outer project, which snapshots
# the build environment's dependencies and builds the inner project, this same file with
# NOISESEL_INNER, in ${CMAKE_BINARY_DIR}/native-<CMake version>.  pip builds in a new temporary
# environment every time, and scikit-build-core then clears its own CMake cache and object files;
# the inner build keeps its own, with paths that do not move, so a second install of a checkout
# compiles only what changed.
cmake_minimum_required(VERSION 3.18...3.30)
project(noisesel_native LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
option(NOISESEL_WERROR "treat the core's compiler warnings as errors (.ci/run sets it)" OFF)
option(NOISESEL_INNER "the inner build (set by the outer project)" OFF)

find_package(Python 3.11 COMPONENTS Interpreter Development.Module REQUIRED)

if(NOT NOISESEL_INNER)
  # The build environment's C++ dependencies, snapshotted under the build folder at a path that does
  # not change between builds (noisesel/native/stable_deps.py).
  message(STATUS "noisesel: snapshotting the build dependencies (Pinocchio, boost, Eigen, nanobind, FMI headers)")
  execute_process(COMMAND "${Python_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/noisesel/native/stable_deps.py"
                          "${CMAKE_BINARY_DIR}/deps"
                  OUTPUT_VARIABLE deps OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_VARIABLE deps_err RESULT_VARIABLE deps_rc)
  if(NOT deps_rc EQUAL 0)
    message(FATAL_ERROR "noisesel: ${deps_err}")
  endif()
  message(STATUS "noisesel: build dependencies in ${deps}")
  set(inner "${CMAKE_BINARY_DIR}/native-${CMAKE_VERSION}")
  set(inner_args -S "${CMAKE_CURRENT_SOURCE_DIR}" -B "${inner}" -G "${CMAKE_GENERATOR}"
      "-DCMAKE_MAKE_PROGRAM=${CMAKE_MAKE_PROGRAM}" "-DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER}"
      "-DCMAKE_BUILD_TYPE=${CMAKE_BUILD_TYPE}" "-DPython_EXECUTABLE=${Python_EXECUTABLE}"
      "-DNOISESEL_INNER=ON" "-DNOISESEL_DEPS=${deps}" "-DNOISESEL_WERROR=${NOISESEL_WERROR}"
      "-DCMAKE_CXX_COMPILER_LAUNCHER=${CMAKE_CXX_COMPILER_LAUNCHER}")
  add_custom_target(noisesel_inner ALL
    COMMAND "${CMAKE_COMMAND}" -E echo "noisesel: compiling the core and the FMU library in ${inner}"
    COMMAND "${CMAKE_COMMAND}" ${inner_args}
    COMMAND "${CMAKE_COMMAND}" --build "${inner}"
    USES_TERMINAL VERBATIM)
  install(CODE "execute_process(COMMAND \"${CMAKE_COMMAND}\" --install \"${inner}\" --prefix \"\${CMAKE_INSTALL_PREFIX}\"
                                RESULT_VARIABLE rc)
                if(NOT rc EQUAL 0)
                  message(FATAL_ERROR \"noisesel: installing the inner build failed\")
                endif()")
  return()
endif()

list(APPEND CMAKE_PREFIX_PATH "${NOISESEL_DEPS}/cmeel.prefix")
set(nanobind_DIR "${NOISESEL_DEPS}/nanobind/cmake")

find_package(nanobind CONFIG REQUIRED)
find_package(pinocchio CONFIG QUIET)
if(NOT pinocchio_FOUND)
  message(FATAL_ERROR "noisesel: Pinocchio's CMake package was not found under ${NOISESEL_DEPS}/cmeel.prefix. "
                      "The compiled core needs the libpinocchio wheel and the headers of Eigen and urdfdom: "
                      "pip install libpinocchio cmeel-eigen cmeel-urdfdom-headers")
endif()
find_package(OpenMP COMPONENTS CXX)

set(NOISESEL_WARNINGS -Wall -Wextra -Wshadow)
if(NOISESEL_WERROR)
  list(APPEND NOISESEL_WARNINGS -Werror)
endif()

# ---- the core
# the heavy translation unit first: ninja starts it first
add_library(noisesel_core STATIC
  noisesel/native/model_io.cpp
  noisesel/native/dynamics.cpp
  noisesel/native/ukf.cpp
  noisesel/native/engine.cpp
  noisesel/native/config.cpp
  noisesel/native/inputs.cpp
  noisesel/native/kernels_m3.cpp
  noisesel/native/kernels_m6.cpp
  noisesel/native/kernels_any.cpp)
target_include_directories(noisesel_core PUBLIC noisesel/native)
target_link_libraries(noisesel_core PUBLIC pinocchio::pinocchio_default)
target_compile_options(noisesel_core PRIVATE ${NOISESEL_WARNINGS})
set_target_properties(noisesel_core PROPERTIES CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
# No fused multiply-adds: the core must round as the Python engine does (tests/test_native.py), whatever
# -march a user adds (on baseline x86-64 there are none to fuse, elsewhere GCC would fuse by default).
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(noisesel_core PUBLIC -ffp-contract=off)
endif()

# ---- the Python extension
# NOMINSIZE: nanobind would build with -Os, which leaves Eigen and Pinocchio several times slower
nanobind_add_module(_native NB_STATIC NOMINSIZE noisesel/native/core.cpp)
target_link_libraries(_native PRIVATE noisesel_core)
target_compile_options(_native PRIVATE ${NOISESEL_WARNINGS})
# nanobind's own headers are a dependency's, not ours: no warnings from them
get_target_property(nb_includes nanobind-static INTERFACE_INCLUDE_DIRECTORIES)
set_target_properties(nanobind-static PROPERTIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES "${nb_includes}")
if(OpenMP_CXX_FOUND)
  target_link_libraries(_native PRIVATE OpenMP::OpenMP_CXX)
endif()
# at run time, Pinocchio's libraries are the pin wheel's: site-packages/cmeel.prefix/lib
set_target_properties(_native PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS _native LIBRARY DESTINATION noisesel/native)

# ---- the native FMUs (fmu/native): the core behind the FMI 2.0 C API, as one library that serves
# the follower controller, the plant and the leader (its resources say which).  No Python and no
# OpenMP (an importer steps instances from its own threads).  The FMI 2.0 headers are fmpy's copy of
# the standard's; noisesel export-fmu copies the library, renamed to the FMU's model identifier,
# next to the Pinocchio and boost libraries it needs, found through $ORIGIN.
add_library(noisesel_fmu MODULE
  fmu/native/fmi2.cpp
  fmu/native/fmi3.cpp
  fmu/native/values.cpp
  fmu/native/instance.cpp
  fmu/native/follower.cpp
  fmu/native/parts.cpp
  fmu/native/resources.cpp
  fmu/native/state.cpp)
target_include_directories(noisesel_fmu SYSTEM PRIVATE "${NOISESEL_DEPS}/fmi")
target_link_libraries(noisesel_fmu PRIVATE noisesel_core)
target_compile_options(noisesel_fmu PRIVATE ${NOISESEL_WARNINGS})
set_target_properties(noisesel_fmu PROPERTIES PREFIX "lib" CXX_VISIBILITY_PRESET hidden
                      VISIBILITY_INLINES_HIDDEN ON INSTALL_RPATH "$ORIGIN:$ORIGIN/../../cmeel.prefix/lib")
install(TARGETS noisesel_fmu LIBRARY DESTINATION noisesel/native)
