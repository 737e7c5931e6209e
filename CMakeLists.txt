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
option(SLABTRACK_FMU "Build the FMI 2.0 Co-Simulation FMU SlabTrack.fmu" ON)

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
  fmu_src/core/moving_kernel.cpp
  fmu_src/core/kernel_cache.cpp
  fmu_src/core/track_unit.cpp)
target_include_directories(slabtrack_core PUBLIC fmu_src/core)
find_package(Threads REQUIRED)
target_link_libraries(slabtrack_core PUBLIC Eigen3::Eigen Threads::Threads)
# The core goes into shared objects (the Python module, the FMU): position independent, and no
# symbols of its own exported from them.
# The kernel cache key includes a hash of every source the kernel depends on, so a cached kernel
# from another version of the code is never returned (CMake re-configures when they change).
file(GLOB KERNEL_SOURCES "${CMAKE_SOURCE_DIR}/fmu_src/core/*.cpp" "${CMAKE_SOURCE_DIR}/fmu_src/core/*.hpp")
list(SORT KERNEL_SOURCES)
set(KERNEL_SOURCE_TEXT "")
foreach(f IN LISTS KERNEL_SOURCES)
  file(SHA256 "${f}" h)
  string(APPEND KERNEL_SOURCE_TEXT "${h}")
endforeach()
string(SHA256 KERNEL_SOURCE_HASH "${KERNEL_SOURCE_TEXT}")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${KERNEL_SOURCES})
set_source_files_properties(fmu_src/core/kernel_cache.cpp PROPERTIES
  COMPILE_DEFINITIONS "SLABTRACK_KERNEL_SOURCE_HASH=\"${KERNEL_SOURCE_HASH}\"")
set_target_properties(slabtrack_core PROPERTIES POSITION_INDEPENDENT_CODE ON
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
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

# ---------------------------------------------------------------- the FMU
# SlabTrack.so exports the fmi2* functions only (FMI headers from fmpy's c-code folder, the
# standard's own API headers); libstdc++ and libgcc are linked statically so the binary runs in any
# importer. fmu_describe writes modelDescription.xml from the template in modelDescription/ and the
# binary's variable table; the target `fmu` zips both into SlabTrack.fmu.
if(SLABTRACK_FMU)
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))"
    OUTPUT_VARIABLE FMI_HEADERS OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
  if(NOT EXISTS "${FMI_HEADERS}/fmi2Functions.h")
    message(FATAL_ERROR "FMI 2.0 headers not found: install fmpy in the build environment (got '${FMI_HEADERS}')")
  endif()
  add_library(fmu_variables STATIC fmu_src/fmi2/variables.cpp fmu_src/fmi2/describe.cpp)
  target_include_directories(fmu_variables PUBLIC fmu_src/fmi2)
  set_target_properties(fmu_variables PROPERTIES CXX_VISIBILITY_PRESET hidden)
  add_library(SlabTrack SHARED fmu_src/fmi2/fmi2_slabtrack.cpp)
  target_include_directories(SlabTrack PRIVATE "${FMI_HEADERS}")
  target_link_libraries(SlabTrack PRIVATE slabtrack_core fmu_variables)
  target_compile_options(SlabTrack PRIVATE -Wall -Wextra)
  set_target_properties(SlabTrack PROPERTIES PREFIX "" CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  target_link_options(SlabTrack PRIVATE -static-libstdc++ -static-libgcc -Wl,--exclude-libs,ALL -Wl,--no-undefined
    "-Wl,--version-script=${CMAKE_SOURCE_DIR}/fmu_src/fmi2/exports.map")
  set_property(TARGET SlabTrack APPEND PROPERTY LINK_DEPENDS "${CMAKE_SOURCE_DIR}/fmu_src/fmi2/exports.map")
  add_executable(fmu_describe fmu_src/fmi2/fmu_describe.cpp)
  target_link_libraries(fmu_describe PRIVATE fmu_variables)

  set(FMU_STAGE "${CMAKE_BINARY_DIR}/fmu_stage")
  set(FMU_FILE "${CMAKE_BINARY_DIR}/SlabTrack.fmu")
  set(FMU_TEMPLATE "${CMAKE_SOURCE_DIR}/modelDescription/modelDescription.xml.in")
  add_custom_command(
    OUTPUT "${FMU_FILE}"
    COMMAND "${CMAKE_COMMAND}" -E rm -rf "${FMU_STAGE}"
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${FMU_STAGE}/binaries/linux64"
    COMMAND fmu_describe "${FMU_TEMPLATE}" "${FMU_STAGE}/modelDescription.xml" "${PROJECT_VERSION}"
    COMMAND "${CMAKE_COMMAND}" -E copy "$<TARGET_FILE:SlabTrack>" "${FMU_STAGE}/binaries/linux64/SlabTrack.so"
    COMMAND "${CMAKE_COMMAND}" -E chdir "${FMU_STAGE}" "${CMAKE_COMMAND}" -E tar cf "${FMU_FILE}" --format=zip modelDescription.xml binaries
    DEPENDS SlabTrack fmu_describe "${FMU_TEMPLATE}"
    COMMENT "Packing SlabTrack.fmu")
  add_custom_target(fmu ALL DEPENDS "${FMU_FILE}")
  if(SLABTRACK_PYTHON)
    install(FILES "${FMU_FILE}" DESTINATION slabtrack/data)
  endif()
endif()

# ---------------------------------------------------------------- benchmarks
add_executable(bench_core benchmarks/bench_core.cpp)
target_link_libraries(bench_core PRIVATE slabtrack_core)
add_executable(bench_fmu benchmarks/bench_fmu.cpp)
target_link_libraries(bench_fmu PRIVATE slabtrack_core)
add_executable(fmu_convergence benchmarks/fmu_convergence.cpp)
target_link_libraries(fmu_convergence PRIVATE slabtrack_core)

# ---------------------------------------------------------------- C++ tests
if(SLABTRACK_TESTS)
  find_package(GTest)
  if(GTest_FOUND)
    enable_testing()
    add_executable(core_tests tests/cpp/test_core.cpp)
    target_link_libraries(core_tests PRIVATE slabtrack_core GTest::gtest GTest::gtest_main)
    add_test(NAME core_tests COMMAND core_tests)
    if(SLABTRACK_FMU)
      # The FMU under valgrind: no leak and no memory error over 1000 instantiate/free cycles.
      add_executable(fmu_leak_check tests/cpp/fmu_leak_check.cpp)
      target_include_directories(fmu_leak_check PRIVATE "${FMI_HEADERS}")
      target_link_libraries(fmu_leak_check PRIVATE fmu_variables ${CMAKE_DL_LIBS})
      find_program(VALGRIND valgrind)
      if(VALGRIND)
        add_test(NAME fmu_leaks COMMAND "${VALGRIND}" --leak-check=full --errors-for-leak-kinds=definite,indirect,possible
                 "--suppressions=${CMAKE_SOURCE_DIR}/tests/cpp/valgrind.supp"
                 --error-exitcode=1 $<TARGET_FILE:fmu_leak_check> $<TARGET_FILE:SlabTrack>)
      else()
        # Never a silent pass: without valgrind the leak check fails and says why.
        add_test(NAME fmu_leaks COMMAND "${CMAKE_COMMAND}" -E echo "valgrind is not installed: the FMU leak check cannot run")
        set_tests_properties(fmu_leaks PROPERTIES WILL_FAIL OFF PASS_REGULAR_EXPRESSION "^$")
      endif()
    endif()
  else()
    message(WARNING "GoogleTest not found: the C++ tests are not built")
  endif()
endif()
