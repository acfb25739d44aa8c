# rdvo_geometry: SE(3)/SO(3), camera, inverse warp, composite poses, view weights, flows, photometric.
file(GLOB RDVO_GEOMETRY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_GEOMETRY_SOURCES EXCLUDE REGEX ".*_(test|fuzz)\\.cc$")
add_library(rdvo_geometry STATIC ${RDVO_GEOMETRY_SOURCES})
rdvo_torch_target(rdvo_geometry)

file(GLOB RDVO_GEOMETRY_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(test_src ${RDVO_GEOMETRY_TESTS})
  get_filename_component(test_name ${test_src} NAME_WE)
  rdvo_add_test(geometry_${test_name} SOURCES ${test_src} TORCH LIBS rdvo_geometry LABELS geometry
    TIMEOUT 120)
endforeach()
