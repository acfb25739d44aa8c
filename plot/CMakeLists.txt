# rdvo_plot: figures of line-plot panels (SVG by hand, PNG with OpenCV, one layout) and `rdvo plot`'s
# training curves from metrics.jsonl. No torch.
add_library(rdvo_plot STATIC figure.cc metrics_plot.cc)
target_link_libraries(rdvo_plot PUBLIC rdvo_common rdvo_eval nlohmann_json::nlohmann_json opencv_core
  opencv_imgproc opencv_imgcodecs)
target_include_directories(rdvo_plot PUBLIC ${OpenCV_INCLUDE_DIRS})

# Known metrics.jsonl -> polylines (count, extreme coordinates, log axes), PNG pixels on the curves,
# resumed runs, and `rdvo plot`'s errors through the binary.
rdvo_add_test(plot_metrics_plot_test SOURCES metrics_plot_test.cc LIBS rdvo_plot LABELS "train;plot" TIMEOUT 120)
