# libFuzzer targets for rdvo's parsers (configured instead of the rest of the tree when RDVO_FUZZ=ON;
# see the top-level CMakeLists.txt and scripts/fuzz.sh). The parsers need no LibTorch, so neither do
# these targets: the parser sources are compiled here directly, with -fsanitize=fuzzer-no-link and
# ASan+UBSan, into one static library.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "RDVO_FUZZ=ON needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++ "
                      "-DCMAKE_C_COMPILER=clang (scripts/fuzz.sh does)")
endif()

find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBZIP REQUIRED IMPORTED_TARGET libzip)

set(RDVO_FUZZ_SAN -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)

add_library(rdvo_fuzz_parsers STATIC
  ${CMAKE_SOURCE_DIR}/common/atomic_file.cc
  ${CMAKE_SOURCE_DIR}/preprocess/calib.cc
  ${CMAKE_SOURCE_DIR}/preprocess/kitti_raw.cc
  ${CMAKE_SOURCE_DIR}/preprocess/hdf5_access.cc
  ${CMAKE_SOURCE_DIR}/preprocess/manifest.cc
  ${CMAKE_SOURCE_DIR}/preprocess/shard.cc
  ${CMAKE_SOURCE_DIR}/geometry/pose_io.cc
  ${CMAKE_SOURCE_DIR}/geometry/se3_eigen.cc)
target_include_directories(rdvo_fuzz_parsers PUBLIC ${CMAKE_SOURCE_DIR} ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS}
  ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(rdvo_fuzz_parsers PUBLIC RDVO_VERSION="${PROJECT_VERSION}" ${HDF5_C_DEFINITIONS}
  ${HDF5_DEFINITIONS})
target_compile_options(rdvo_fuzz_parsers PUBLIC ${RDVO_FUZZ_SAN} PRIVATE -fsanitize=fuzzer-no-link)
target_link_options(rdvo_fuzz_parsers PUBLIC -fsanitize=address,undefined)
if(TARGET hdf5::hdf5)
  set(RDVO_FUZZ_HDF5 hdf5::hdf5)
else()
  set(RDVO_FUZZ_HDF5 ${HDF5_C_LIBRARIES})
endif()
target_link_libraries(rdvo_fuzz_parsers PUBLIC Eigen3::Eigen ${OpenCV_LIBS} ${RDVO_FUZZ_HDF5}
  nlohmann_json::nlohmann_json PkgConfig::LIBZIP)

foreach(name calib pose oxts manifest shard)
  add_executable(${name}_fuzz ${name}_fuzz.cc)
  target_compile_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
  target_link_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name}_fuzz PRIVATE rdvo_fuzz_parsers)
endforeach()

add_executable(make_seeds make_seeds.cc)
target_link_libraries(make_seeds PRIVATE rdvo_fuzz_parsers)
