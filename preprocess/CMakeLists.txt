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
  nlohmann_json::nlohmann_json PkgConfig::LIBZIP)

file(GLOB RDVO_PREPROCESS_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(test_src ${RDVO_PREPROCESS_TESTS})
  get_filename_component(test_name ${test_src} NAME_WE)
  rdvo_add_test(preprocess_${test_name} SOURCES ${test_src} TORCH LIBS rdvo_preprocess LABELS preprocess
    TIMEOUT 300)
endforeach()
