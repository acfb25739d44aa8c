# rdvo_model: ConvLSTM cell, DepthNet (Table 1), PoseNet (Table 2), ModelConfig presets, checkpoints, export.
file(GLOB RDVO_MODEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_MODEL_SOURCES EXCLUDE REGEX ".*_(test|fuzz)\\.cc$")
add_library(rdvo_model STATIC ${RDVO_MODEL_SOURCES})
rdvo_torch_target(rdvo_model)
target_link_libraries(rdvo_model PUBLIC rdvo_geometry nlohmann_json::nlohmann_json)

file(GLOB RDVO_MODEL_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(test_src ${RDVO_MODEL_TESTS})
  get_filename_component(test_name ${test_src} NAME_WE)
  rdvo_add_test(model_${test_name} SOURCES ${test_src} TORCH LIBS rdvo_model LABELS model TIMEOUT 300)
endforeach()
