# rdvo_preprocess: dataset readers, keyframe rule, HDF5 shard writer/reader, manifest, synthetic scenes.
# Every *.cc except *_test.cc / *_fuzz.cc joins the library (synth*.cc included automatically).
file(GLOB RDVO_PREPROCESS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_PREPROCESS_SOURCES EXCLUDE REGEX ".*_(test|fuzz)\\.cc$")
add_library(rdvo_preprocess STATIC ${RDVO_PREPROCESS_SOURCES})
# No torch in preprocess itself, but rdvo_geometry is a torch target: reuse the PCH for consistency.
rdvo_torch_target(rdvo_preprocess)
if(TARGET hdf5::hdf5)
  set(RDVO_HDF5_LIBS hdf5::hdf5)
else()
  set(RDVO_HDF5_LIBS ${HDF5_C_LIBRARIES})
endif()
target_include_directories(rdvo_preprocess PUBLIC ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(rdvo_preprocess PUBLIC ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
target_link_libraries(rdvo_preprocess PUBLIC rdvo_geometry ${OpenCV_LIBS} ${RDVO_HDF5_LIBS}
  nlohmann_json::nlohmann_json PkgConfig::LIBZIP PkgConfig::ISAL ZLIB::ZLIB)

# area_resize.cc must round exactly as OpenCV's INTER_AREA (separate multiply and add): no FMA
# contraction even when a user builds with -march=native. Without the torch PCH, whose flags would differ.
set_source_files_properties(area_resize.cc PROPERTIES COMPILE_OPTIONS "-ffp-contract=off" SKIP_PRECOMPILE_HEADERS ON)

file(GLOB RDVO_PREPROCESS_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
list(FILTER RDVO_PREPROCESS_TESTS EXCLUDE REGEX ".*/file_lock_test\\.cc$")  # registered below
foreach(test_src ${RDVO_PREPROCESS_TESTS})
  get_filename_component(test_name ${test_src} NAME_WE)
  rdvo_add_test(preprocess_${test_name} SOURCES ${test_src} TORCH LIBS rdvo_preprocess LABELS preprocess
    TIMEOUT 300)
endforeach()

# Shards on a file system without file locks (hdf5_access.h): file_lock_test runs with nolock_shim.c
# preloaded, which refuses flock()/fcntl() locks below one folder, into the test and every process it
# starts (rdvo preprocess/inspect, mpirun + 2 ranks of rdvo train). The shim is built without sanitizers:
# it loads before their runtime, which then must not insist on coming first.
add_library(rdvo_nolock_shim MODULE nolock_shim.c)
target_link_libraries(rdvo_nolock_shim PRIVATE ${CMAKE_DL_LIBS})
if(RDVO_SANITIZE)
  target_compile_options(rdvo_nolock_shim PRIVATE -fno-sanitize=all)
  target_link_options(rdvo_nolock_shim PRIVATE -fno-sanitize=all)
endif()
rdvo_add_test(preprocess_file_lock_test SOURCES file_lock_test.cc TORCH LIBS rdvo_preprocess ${CMAKE_DL_LIBS}
  LABELS preprocess io TIMEOUT 300
  ENV "LD_PRELOAD=$<TARGET_FILE:rdvo_nolock_shim>" OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1)
add_dependencies(preprocess_file_lock_test rdvo_nolock_shim rdvo)
if(RDVO_SANITIZE)
  set_property(TEST preprocess_file_lock_test APPEND PROPERTY ENVIRONMENT_MODIFICATION
    "ASAN_OPTIONS=string_append::verify_asan_link_order=0")
endif()
