cmake_minimum_required(VERSION 3.18)
project(slabtrack LANGUAGES CXX VERSION 0.1.0)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(SLABTRACK_PYTHON "Build the Python extension (nanobind)" ON)
option(SLABTRACK_TESTS "Build the C++ tests (GoogleTest)" ON)

# ---------------------------------------------------------------- Eigen from PyPI (cmeel-eigen)
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import cmeel, os; print(os.path.join(os.path.dirname(os.path.dirname(cmeel.__file__)), 'cmeel.prefix'))"
  OUTPUT_VARIABLE CMEEL_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(CMEEL_PREFIX)
  list(APPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
endif()
find_package(Eigen3 3.4 REQUIRED NO_MODULE)

# ---------------------------------------------------------------- the numerical core
add_library(slabtrack_core STATIC
  fmu_src/core/types.cpp
  fmu_src/core/beam.cpp
  fmu_src/core/params.cpp
  fmu_src/core/support.cpp
  fmu_src/core/cell.cpp
  fmu_src/core/quadrature.cpp
  fmu_src/core/track.cpp
  fmu_src/core/moving_kernel.cpp)
target_include_directories(slabtrack_core PUBLIC fmu_src/core)
target_link_libraries(slabtrack_core PUBLIC Eigen3::Eigen)
target_compile_options(slabtrack_core PRIVATE -Wall -Wextra)

# ---------------------------------------------------------------- Python extension
if(SLABTRACK_PYTHON)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
    OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE)
  find_package(nanobind CONFIG REQUIRED)
  nanobind_add_module(_core NB_STATIC fmu_src/python/module.cpp)
  target_link_libraries(_core PRIVATE slabtrack_core)
  install(TARGETS _core LIBRARY DESTINATION slabtrack)
endif()

# ---------------------------------------------------------------- benchmarks
add_executable(bench_core benchmarks/bench_core.cpp)
target_link_libraries(bench_core PRIVATE slabtrack_core)

# ---------------------------------------------------------------- C++ tests
if(SLABTRACK_TESTS)
  find_package(GTest)
  if(GTest_FOUND)
    enable_testing()
    add_executable(core_tests tests/cpp/test_core.cpp)
    target_link_libraries(core_tests PRIVATE slabtrack_core GTest::gtest GTest::gtest_main)
    add_test(NAME core_tests COMMAND core_tests)
  else()
    message(WARNING "GoogleTest not found: the C++ tests are not built")
  endif()
endif()
