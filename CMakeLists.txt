cmake_minimum_required(VERSION 3.22)
project(rdvo VERSION 0.1.0 LANGUAGES CXX C)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(RDVO_USE_CCACHE "Compile through ccache when available" ON)
option(RDVO_USE_PCH "Precompile the LibTorch header" ON)
option(RDVO_SANITIZE "Build with ASan+UBSan" OFF)
option(RDVO_FUZZ "Build only the libFuzzer targets of fuzz/ (clang; no LibTorch)" OFF)

if(RDVO_USE_CCACHE)
  find_program(CCACHE_PROGRAM ccache)
  if(CCACHE_PROGRAM)
    # The settings must reach ccache at *build* time (an ENV set here only
    # lives during configure): without pch sloppiness ccache refuses every
    # PCH user ("could not use precompiled header"), and without a base dir
    # a clone in another folder (CI, a worktree) never hits the cache.
    set(CMAKE_CXX_COMPILER_LAUNCHER
        ${CMAKE_COMMAND} -E env
        "CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime"
        "CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}"
        ${CCACHE_PROGRAM})
  endif()
endif()

# Fuzz build: the parsers need no LibTorch, so this tree configures fuzz/ alone (scripts/fuzz.sh).
if(RDVO_FUZZ)
  add_subdirectory(fuzz)
  return()
endif()

if(RDVO_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# -O2 keeps compile times shorter than -O3 with no measurable runtime loss here: the hot paths
# are inside LibTorch / OpenBLAS.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wno-unused-parameter -Winvalid-pch)

find_package(Torch REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio video dnn)  # dnn: tests/export_formats_test
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(MPI REQUIRED COMPONENTS C)
find_package(nlohmann_json REQUIRED)
find_package(GTest REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(GFLAGS REQUIRED IMPORTED_TARGET gflags)
pkg_check_modules(GLOG REQUIRED IMPORTED_TARGET libglog)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)
# ISA-L: CRC-32C (tensorboard/) and the fast deflate of shard chunks (preprocess/chunk_codec.cc).
pkg_check_modules(ISAL REQUIRED IMPORTED_TARGET GLOBAL libisal)
find_package(ZLIB REQUIRED)
find_package(benchmark QUIET)
find_package(OpenMP REQUIRED COMPONENTS CXX)

# Torch's CMake config adds flags through TORCH_CXX_FLAGS; keep them on every target so that one
# precompiled header can be reused everywhere (-Winvalid-pch rejects mismatched definitions).
set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} ${TORCH_CXX_FLAGS}")

# One interface target carrying the common deps for all rdvo libraries.
add_library(rdvo_common INTERFACE)
target_include_directories(rdvo_common INTERFACE ${CMAKE_SOURCE_DIR})
target_link_libraries(rdvo_common INTERFACE PkgConfig::GLOG PkgConfig::GFLAGS Eigen3::Eigen OpenMP::OpenMP_CXX
  rdvo_files)
# No absolute paths on compile lines: they would differ between clones and defeat ccache (base dir).
# Tests get the source dir from CTest's environment (RDVO_SOURCE_DIR); the binary from a generated
# header that only apps/cmd_bench.cc includes.
target_compile_definitions(rdvo_common INTERFACE RDVO_VERSION="${PROJECT_VERSION}")

# The torch PCH: built once (rdvo_pch), reused by every target that includes torch.
add_library(rdvo_pch STATIC cmake/pch_dummy.cc)
target_link_libraries(rdvo_pch PUBLIC rdvo_common ${TORCH_LIBRARIES})
if(RDVO_USE_PCH)
  target_precompile_headers(rdvo_pch PRIVATE cmake/rdvo_pch.h)
endif()

# rdvo_torch_target(<target>): link torch and reuse the shared PCH.
function(rdvo_torch_target tgt)
  target_link_libraries(${tgt} PUBLIC rdvo_common ${TORCH_LIBRARIES})
  if(RDVO_USE_PCH)
    target_precompile_headers(${tgt} REUSE_FROM rdvo_pch)
  endif()
endfunction()

# Test timeouts are scaled by RDVO_TEST_TIMEOUT_SCALE (scripts/sanitize.sh sets 4: ASan + UBSan at -O1
# run the slow tests 3-4x longer; a loaded machine may want 2-3). rdvo_scaled_timeout(<var> <seconds>)
# sets <var> to the scaled value. One knob: the value chosen at configure time (default: the environment
# variable of that name, else 1) also reaches every test's environment, where the waits inside the
# tests (tests/test_util.h TimeoutScale, cluster/slurm_test.sh) read it.
if(DEFINED ENV{RDVO_TEST_TIMEOUT_SCALE})
  set(rdvo_default_timeout_scale $ENV{RDVO_TEST_TIMEOUT_SCALE})
else()
  set(rdvo_default_timeout_scale 1)
endif()
set(RDVO_TEST_TIMEOUT_SCALE ${rdvo_default_timeout_scale} CACHE STRING "Factor applied to every test's TIMEOUT (integer)")
if(NOT RDVO_TEST_TIMEOUT_SCALE MATCHES "^[1-9][0-9]*$")
  message(FATAL_ERROR "RDVO_TEST_TIMEOUT_SCALE must be a positive integer, got '${RDVO_TEST_TIMEOUT_SCALE}'")
endif()
set(RDVO_TEST_SCALE_ENV "RDVO_TEST_TIMEOUT_SCALE=${RDVO_TEST_TIMEOUT_SCALE}")
function(rdvo_scaled_timeout var seconds)
  math(EXPR scaled "${seconds} * ${RDVO_TEST_TIMEOUT_SCALE}")
  set(${var} ${scaled} PARENT_SCOPE)
endfunction()

# main() of the GoogleTest binaries: GoogleTest's, plus the skip report of tests/skip_report.h (one line
# per skipped test; exit 77 = every test skipped, which CTest shows as "Skipped").
add_library(rdvo_gtest_main STATIC tests/gtest_main.cc)
target_include_directories(rdvo_gtest_main PUBLIC ${CMAKE_SOURCE_DIR})
target_link_libraries(rdvo_gtest_main PUBLIC GTest::gtest)

# rdvo_add_test(<name> SOURCES ... LIBS ... [LABELS ...] [TIMEOUT s] [CASES Suite.Case ...] [ENV VAR=value ...]
#               [TORCH] [SERIAL])
# With CASES: one ctest entry <name>_<Case> per GoogleTest case (--gtest_filter), each with the whole
# TIMEOUT, for binaries whose cases take minutes each (the learning tests). SERIAL: RUN_SERIAL entries.
include(CTest)
function(rdvo_add_test name)
  cmake_parse_arguments(A "TORCH;SERIAL" "TIMEOUT" "SOURCES;LIBS;LABELS;CASES;ENV" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE ${A_LIBS} GTest::gtest rdvo_gtest_main)
  if(A_TORCH)
    rdvo_torch_target(${name})
  else()
    target_link_libraries(${name} PRIVATE rdvo_common)
  endif()
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 600)
  endif()
  rdvo_scaled_timeout(A_TIMEOUT ${A_TIMEOUT})
  set(entries)
  if(A_CASES)
    foreach(case ${A_CASES})
      string(REGEX REPLACE "^.*\\." "" short ${case})
      add_test(NAME ${name}_${short} COMMAND ${name} --gtest_filter=${case})
      list(APPEND entries ${name}_${short})
    endforeach()
  else()
    add_test(NAME ${name} COMMAND ${name})
    set(entries ${name})
  endif()
  set(env "RDVO_SOURCE_DIR=${CMAKE_SOURCE_DIR}" "RDVO_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data"
      "RDVO_BIN=${CMAKE_BINARY_DIR}/apps/rdvo" "OMP_NUM_THREADS=1" "${RDVO_TEST_SCALE_ENV}" ${A_ENV})
  set_tests_properties(${entries} PROPERTIES TIMEOUT ${A_TIMEOUT} SKIP_RETURN_CODE 77 ENVIRONMENT "${env}")
  if(A_LABELS)
    set_tests_properties(${entries} PROPERTIES LABELS "${A_LABELS}")
  endif()
  if(A_SERIAL)
    set_tests_properties(${entries} PROPERTIES RUN_SERIAL ON)
  endif()
endfunction()

add_subdirectory(common)
add_subdirectory(geometry)
add_subdirectory(model)
add_subdirectory(preprocess)
add_subdirectory(pipeline)
add_subdirectory(eval)
add_subdirectory(plot)
add_subdirectory(tensorboard)
add_subdirectory(train)
add_subdirectory(apps)
add_subdirectory(tests)
add_subdirectory(cluster)
add_subdirectory(bench)

# Tests that run the `rdvo` binary (testing::RdvoBin) build it first: without it they would only skip.
foreach(t eval_cli_test eval_odom_ref_test preprocess_bad_input_test preprocess_cli_test preprocess_synth_test
        model_export_test export_formats_test demo_test
        cli_test fault_test tensorboard_test plot_metrics_plot_test)
  if(TARGET ${t})
    add_dependencies(${t} rdvo)
  endif()
endforeach()
