# rdvo_eval: depth metrics (Eigen protocol), KITTI odometry metrics, alignment, plots, .npy IO.
# Eigen + OpenCV only; it links rdvo_geometry for pose_io (Eigen-only code inside that library).
file(GLOB RDVO_EVAL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_EVAL_SOURCES EXCLUDE REGEX ".*_(test|fuzz)\\.cc$")
list(FILTER RDVO_EVAL_SOURCES EXCLUDE REGEX ".*/(infer|eigen_split)\\.cc$")
add_library(rdvo_eval STATIC ${RDVO_EVAL_SOURCES})
target_link_libraries(rdvo_eval PUBLIC rdvo_common rdvo_geometry nlohmann_json::nlohmann_json
  opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(rdvo_eval PUBLIC ${OpenCV_INCLUDE_DIRS})

set(RDVO_EVAL_TESTS npy_test depth_metrics_test odom_metrics_test plot_test)
foreach(t ${RDVO_EVAL_TESTS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${t}.cc)
    rdvo_add_test(eval_${t} SOURCES ${t}.cc LIBS rdvo_eval LABELS eval TIMEOUT 120)
  endif()
endforeach()

# rdvo_infer: streaming inference (needs the model and pipeline libraries).
if(TARGET rdvo_model AND TARGET rdvo_pipeline AND TARGET rdvo_preprocess AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/infer.cc)
  # eigen_split.cc: Eigen-split evaluation of a checkpoint (LiDAR GT through rdvo_preprocess, the streaming runner).
  add_library(rdvo_infer STATIC infer.cc eigen_split.cc)
  rdvo_torch_target(rdvo_infer)
  target_link_libraries(rdvo_infer PUBLIC rdvo_eval rdvo_model rdvo_pipeline rdvo_preprocess opencv_videoio)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/infer_test.cc)
    rdvo_add_test(eval_infer_test SOURCES infer_test.cc TORCH LIBS rdvo_infer LABELS eval TIMEOUT 300)
  endif()
  rdvo_add_test(eval_eigen_split_test SOURCES eigen_split_test.cc TORCH LIBS rdvo_infer LABELS eval TIMEOUT 300)
  # The ground-plane scale against ground truth: KITTI LiDAR (../shared/data) and rdvo synth's exact depth.
  rdvo_add_test(eval_metric_scale_test SOURCES metric_scale_test.cc TORCH LIBS rdvo_infer LABELS eval TIMEOUT 120)
  # End-to-end through the `rdvo` binary (tests/test_util.h RdvoBin): eval-depth (folders and --split eigen),
  # eval-odom and infer, checked against the libraries on the same inputs.
  rdvo_add_test(eval_cli_test SOURCES cli_test.cc TORCH LIBS rdvo_infer LABELS eval TIMEOUT 600)
  add_dependencies(eval_cli_test rdvo)
endif()

# `rdvo eval-odom` against the NumPy re-implementation of kitti-odom-eval (kitti_odom_eval_ref.py, run through
# /usr/bin/python3; skipped with a message when python3 or numpy is absent).
rdvo_add_test(eval_odom_ref_test SOURCES odom_ref_test.cc LIBS rdvo_eval LABELS eval TIMEOUT 600)
add_dependencies(eval_odom_ref_test rdvo)
