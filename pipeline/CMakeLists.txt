# rdvo_pipeline: ShardDataset, DistributedSampler, augmentation, batch loader, prefetcher.
# Every *.cc except *_test.cc joins the library; every *_test.cc becomes pipeline_<name>.
file(GLOB RDVO_PIPELINE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_PIPELINE_SOURCES EXCLUDE REGEX ".*_(test|fuzz)\\.cc$")
if(RDVO_PIPELINE_SOURCES)
  add_library(rdvo_pipeline STATIC ${RDVO_PIPELINE_SOURCES})
  rdvo_torch_target(rdvo_pipeline)
  target_link_libraries(rdvo_pipeline PUBLIC rdvo_preprocess rdvo_geometry nlohmann_json::nlohmann_json)

  file(GLOB RDVO_PIPELINE_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
  foreach(test_src ${RDVO_PIPELINE_TESTS})
    get_filename_component(test_name ${test_src} NAME_WE)
    rdvo_add_test(pipeline_${test_name} SOURCES ${test_src} TORCH LIBS rdvo_pipeline LABELS pipeline
      TIMEOUT 300)
  endforeach()
endif()
